"""A pause of the companion computer is not a silent link; a silent vehicle still is (offboard.deadline).

The app and the emulator run as their own processes and are paused for real with SIGSTOP / SIGCONT while the
vehicle hovers:

* the app paused 150 ms of wall time, three times: the vehicle kept sending, the backlog waits in the app's
  socket, and the app reads it when its ATTITUDE deadline runs instead of failing safe on a "stale" link. The
  flight goes on to the end of its task (exit 0), holds its position, and the summary counts the pauses;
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

from tests.app.emulator_harness import ROOT, Truth, start_emulator

pytestmark = pytest.mark.e2e
SPEEDUP = "3"
OFFBOARD = 6 << 16
HOLD = (4 << 16) | (3 << 24)  # PX4 AUTO.LOITER


def _hovering(truth: Truth, since: float) -> bool:
    """The last 2 s of truth in OFFBOARD, within 5 cm of 2 m altitude and nearly still."""
    recent = [s for s in truth.samples if s.t >= truth.samples[-1].t - 2.0] if truth.samples else []
    return (bool(recent) and recent[0].t >= since and recent[-1].t - recent[0].t >= 1.9
            and all(s.custom_mode == OFFBOARD and s.armed and abs(s.position[2] + 2.0) < 0.05
                    and abs(s.velocity[2]) < 0.1 for s in recent))


async def _until(truth: Truth, predicate, timeout: float = 60.0) -> None:
    t_end = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < t_end, "condition not reached"
        await truth.until_time(truth.samples[-1].t + 0.1 if truth.samples else 0.1)


async def _pause(pid: int, seconds: float) -> None:
    """Stop process ``pid`` for ``seconds`` of wall time (the whole process: every thread, its timers)."""
    os.kill(pid, signal.SIGSTOP)
    try:
        await asyncio.sleep(seconds)
    finally:
        os.kill(pid, signal.SIGCONT)


async def _flight(tmp_path, who: str, pause_s: float, pauses: int):
    async with start_emulator("--speedup", SPEEDUP) as emu:
        truth = Truth()
        await truth.open(emu.truth_url)
        summary = tmp_path / f"{who}.json"
        cmd = [sys.executable, "-m", "offboard.cli", "fly", "--connect", emu.api_url, "--truth", emu.truth_url,
               "--task", "hover", "--arm", "--duration", "12", "--log-dir", str(tmp_path / who), "--no-status",
               "--summary-json", str(summary)]
        app = await asyncio.create_subprocess_exec(*cmd, cwd=str(ROOT), stdout=asyncio.subprocess.DEVNULL,
                                                   stderr=asyncio.subprocess.PIPE)
        try:
            await _until(truth, lambda: _hovering(truth, 0.0), 90.0)
            t_pause = truth.samples[-1].t
            for _ in range(pauses):
                if app.returncode is not None:
                    break
                await _pause(app.pid if who == "app" else emu.proc.pid, pause_s)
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


async def test_a_paused_app_flies_on_and_a_silent_vehicle_fails_safe(tmp_path):
    (code_a, doc_a, err_a, truth_a, t_a), (code_e, doc_e, err_e, truth_e, t_e) = await asyncio.gather(
        _flight(tmp_path, "app", 0.15, 3), _flight(tmp_path, "emulator", 0.5, 1))

    # the app paused: backlog read at the deadline, the task runs to its end
    assert code_a == 0, f"{doc_a.get('exit_reason')}\n{err_a[-2000:]}"
    assert doc_a["exit_reason"].startswith("duration"), doc_a["exit_reason"]
    held = doc_a["app_held_up"]
    print(f"app paused 3 x 150 ms: app_held_up {held}, truth error max {doc_a['truth_error_max_m']:.3f} m")
    assert held["count"] >= 3 and held["max_ms"] >= 100.0, held
    after = [s for s in truth_a.samples if s.t >= t_a]
    assert max(abs(s.position[2] + 2.0) for s in after if s.custom_mode == OFFBOARD) < 0.15
    assert doc_a["truth_error_max_m"] < 0.15

    # the emulator paused: the vehicle was silent while the app ran, which is a lost link
    assert code_e == 3, f"{doc_e.get('exit_reason')}\n{err_e[-2000:]}"
    assert doc_e["exit_reason"].startswith("failsafe: stale ATTITUDE"), doc_e["exit_reason"]
    assert "held up" not in doc_e["exit_reason"]
    assert truth_e.samples[-1].custom_mode == HOLD and truth_e.samples[-1].armed
    assert max(abs(s.position[2] + 2.0) for s in truth_e.samples if s.t >= t_e) < 1.0
