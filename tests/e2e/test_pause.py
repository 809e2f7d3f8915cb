"""A pause of the companion computer is not a silent link; a silent vehicle still is (offboard.telemetry.deadline).

Real time, not lockstep: the subject is wall-clock silence. The app and the emulator run as their own processes
and are paused for real with SIGSTOP / SIGCONT while the vehicle hovers:

* the app paused 150 ms of wall time, three times: the vehicle kept sending, the backlog waits in the app's
  socket, and the app reads it when its ATTITUDE deadline runs instead of failing safe on a "stale" link. The
  flight goes on to the end of its task (exit 0), holds its position, and the summary counts the pauses;
* the app and the emulator paused together 150 ms, three times (a loaded or paused machine running the app
  beside SITL or the emulator; the app resumes first, to silence): the pause is not counted as silence and the
  flight goes on as well;
* the emulator paused 500 ms (the vehicle goes silent while the app runs): the app fails safe to Hold with the
  stale-ATTITUDE message, as for a cut link, and does not blame a pause of its own.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import sys
import time

import pytest

from tests.e2e.harness import IDEAL, IDEAL_VEHICLE, PX4_HOLD, PX4_OFFBOARD, ROOT, Truth, start_emulator

pytestmark = [pytest.mark.e2e, pytest.mark.wall_time("real pauses of real processes: the subject is wall-clock "
                                                      "silence")]
# Free-running at 1x, real time: the subject is wall-clock silence. At 2x, beside the lockstep pool and two busy
# loops (issue 11's load test), one of the three flights never held its hover for 2 s in 90 s of wall time: an app
# that falls behind a free-running vehicle flies worse, the more so the faster the vehicle's clock runs.
SPEEDUP = "1"
HOVER_BAND_M = 0.10  # m about 2 m altitude: "hovering", before the pauses (the bounds after them: 0.15 m)


def _hovering(truth: Truth, since: float) -> bool:
    """The last 2 s of truth in OFFBOARD, within HOVER_BAND_M of 2 m altitude and nearly still."""
    recent = [s for s in truth.samples if s.t >= truth.samples[-1].t - 2.0] if truth.samples else []
    return (bool(recent) and recent[0].t >= since and recent[-1].t - recent[0].t >= 1.9
            and all(s.custom_mode == PX4_OFFBOARD and s.armed and abs(s.position[2] + 2.0) < HOVER_BAND_M
                    and abs(s.velocity[2]) < 0.1 for s in recent))


async def _until(truth: Truth, predicate, timeout: float = 60.0) -> None:
    t_end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() >= t_end:
            s = truth.samples[-1] if truth.samples else None
            raise AssertionError(f"not hovering within {timeout:g} s of wall time; the last truth sample: " + (
                f"t {s.t:.2f} s, custom mode {s.custom_mode}, armed {s.armed}, z {s.position[2]:+.3f} m, "
                f"vz {s.velocity[2]:+.3f} m/s" if s else "none"))
        await truth.until_time(truth.samples[-1].t + 0.1 if truth.samples else 0.1)


async def _pause(pids: list[int], seconds: float) -> None:
    """Stop the processes ``pids`` (in order) for ``seconds`` of wall time; resume them in reverse order."""
    for pid in pids:
        os.kill(pid, signal.SIGSTOP)
    try:
        await asyncio.sleep(seconds)
    finally:
        for pid in reversed(pids):
            os.kill(pid, signal.SIGCONT)


async def _flight(tmp_path, who: str, pause_s: float, pauses: int):
    # the ideal world: the subject is wall-clock silence, judged from a hover held within 5 cm of its altitude
    async with start_emulator(*IDEAL, "--speedup", SPEEDUP) as emu:
        truth = await Truth.open(emu.truth_url)
        summary = tmp_path / f"{who}.json"
        cmd = [sys.executable, "-m", "offboard.cli", "fly", "--connect", emu.api_url, "--truth", emu.truth_url,
               "--task", "hover", "--arm", "--duration", "12", *IDEAL_VEHICLE, "--log-dir", str(tmp_path / who),
               "--no-status",
               "--summary-json", str(summary)]
        app = await asyncio.create_subprocess_exec(*cmd, cwd=str(ROOT), stdout=asyncio.subprocess.DEVNULL,
                                                   stderr=asyncio.subprocess.PIPE)
        try:
            await _until(truth, lambda: _hovering(truth, 0.0), 90.0)
            t_pause = truth.samples[-1].t
            for _ in range(pauses):
                if app.returncode is not None:
                    break
                await _pause({"app": [app.pid], "emulator": [emu.proc.pid], "both": [emu.proc.pid, app.pid]}[who],
                             pause_s)
                await truth.until_time(truth.samples[-1].t + 1.0)
            _, err = await asyncio.wait_for(app.communicate(), 120.0)
        finally:
            if app.returncode is None:
                app.kill()
                await app.wait()
        await truth.until_time(truth.samples[-1].t + 1.0)
        truth.close()
    doc = json.loads(summary.read_text()) if summary.exists() else {}
    return app.returncode, doc, err.decode(), truth, t_pause


def _assert_flew_on(name, code, doc, err, truth, t_pause):
    assert code == 0, f"{name}: {doc.get('exit_reason')}\n{err[-2000:]}"
    assert doc["exit_reason"].startswith("duration"), doc["exit_reason"]
    held = doc["app_held_up"]
    print(f"{name} paused 3 x 150 ms: app_held_up {held}, truth error max {doc['truth_error_max_m']:.3f} m")
    assert held["max_ms"] <= 1000.0, held  # a pause the deadline saw (one read first from the backlog hides it)
    after = [s for s in truth.samples if s.t >= t_pause]
    assert max(abs(s.position[2] + 2.0) for s in after if s.custom_mode == PX4_OFFBOARD) < 0.15
    assert doc["truth_error_max_m"] < 0.15


async def test_a_paused_app_flies_on_and_a_silent_vehicle_fails_safe(tmp_path):
    app, both, (code_e, doc_e, err_e, truth_e, t_e) = await asyncio.gather(
        _flight(tmp_path, "app", 0.15, 3), _flight(tmp_path, "both", 0.15, 3), _flight(tmp_path, "emulator", 0.5, 1))
    _assert_flew_on("app", *app)  # the backlog is read at the deadline
    _assert_flew_on("app and emulator", *both)  # the pause is not counted as silence

    # the emulator paused: the vehicle was silent while the app ran, which is a lost link
    assert code_e == 3, f"{doc_e.get('exit_reason')}\n{err_e[-2000:]}"
    assert doc_e["exit_reason"].startswith("failsafe: stale ATTITUDE"), doc_e["exit_reason"]
    assert "held up" not in doc_e["exit_reason"]
    assert truth_e.samples[-1].custom_mode == PX4_HOLD and truth_e.samples[-1].armed
    assert max(abs(s.position[2] + 2.0) for s in truth_e.samples if s.t >= t_e) < 1.0
