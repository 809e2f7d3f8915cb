"""Lockstep flights repeat (issue: lockstep emulation): two hovers against ``python -m sim --lockstep-at-boot
--seed 5``, each with the app in its own process, run concurrently.

What repeats, and to what tolerance (docs/lockstep.md): the physics and every setpoint are in lockstep, but a
command the app sends from its supervisor (mode change, arming) reaches the emulator either before or after it
stepped its next chunk, so it takes effect within one ATTITUDE period (4 ms) of the same simulated time. The
take-off therefore starts within 4 ms, and the hover figures agree within a few per cent — not bit for bit.
"""

from __future__ import annotations

import asyncio
from pathlib import Path

import pytest

from tests.e2e.harness import IDEAL, fly_subprocess, start_vehicle

pytestmark = pytest.mark.e2e
PERIOD = 0.004  # s, one ATTITUDE period at the app's 250 Hz


HOVER_RAW_REACH = """[task]
kind = "hover"
altitude = 2.0

[reach]  # the raw rule (no low-pass): the figures compared below then start from the same sample in both runs
tolerance = 0.1
speed = 0.2
filter_time = 0.0
"""


async def _hover(tmp_path: Path, name: str) -> dict:
    # the scheduler's determinism in the clean world: the realistic world's telemetry jitter moves the app's arming
    # and mode confirmations by whole retries when the app's start meets the free-running boot differently
    async with start_vehicle(*IDEAL, "--lockstep-at-boot", "--seed", "5") as emu:
        d = tmp_path / name
        d.mkdir()
        task = d / "hover.toml"
        task.write_text(HOVER_RAW_REACH)
        code, summary, err = await fly_subprocess(["--connect", emu.api_url, "--task", "hover", "--arm",
                                                   "--task-file", str(task), "--duration", "3"], d)
    assert code == 0, summary.get("exit_reason", err[-2000:])
    return summary


async def test_two_lockstep_hovers_with_one_seed_give_the_same_figures(tmp_path):
    a, b = await asyncio.gather(_hover(tmp_path, "a"), _hover(tmp_path, "b"))
    print({k: (a[k], b[k]) for k in ("cycles", "position_error_max_m", "position_error_rms_m", "phases")})
    assert a["exit_reason"] == b["exit_reason"] == "duration 3 s reached"
    assert [p for _, p in a["phases"]] == [p for _, p in b["phases"]] == ["takeoff", "hold"]
    assert abs(a["phases"][0][0] - b["phases"][0][0]) <= PERIOD + 1e-9  # the take-off within one period
    assert a["missed_cycles"] == b["missed_cycles"] == 0
    assert abs(a["cycles"] - b["cycles"]) <= 0.01 * a["cycles"]
    assert a["position_error_max_m"] == pytest.approx(b["position_error_max_m"], rel=0.15)
    assert a["position_error_rms_m"] == pytest.approx(b["position_error_rms_m"], rel=0.20)
    assert max(a["position_error_max_m"], b["position_error_max_m"]) < 0.05
