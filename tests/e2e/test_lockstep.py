"""Lockstep flights repeat bit for bit (issue: lockstep emulation): two hovers against ``python -m sim
--lockstep-at-boot --seed 5`` (the harness's default emulator for an app flight), in the realistic world and in
the ``--ideal`` one, and an ArduPilot pair on its realistic world, the app in its own process with ``--lockstep``,
flown at the same time on a shared machine.

Why they repeat (docs/lockstep.md): simulated time waits for the app from boot; every wait of the app counts vehicle
time; the app settles after each message that woke its supervisor, so what it sends is a function of what it
received; the emulator applies what the app sent after an answer at its next wait. So every CSV row, every
setpoint and every summary figure is the same — the wall-clock ones (latencies, wall times) aside.
"""

from __future__ import annotations

import asyncio
import csv
import re
from pathlib import Path

import pytest

from tests.e2e.harness import IDEAL, fly_subprocess, start_vehicle

pytestmark = pytest.mark.e2e
WALL_COLUMNS = {"latency_ms"}  # the only CSV columns that read the wall clock
# summary entries that read the wall clock (or name files): all others must be equal
WALL_KEYS = {"loop_rate_hz_wall", "cpu_share", "context_switches", "latency_ms_p50", "latency_ms_p90",
             "latency_ms_p99", "latency_ms_max", "app_held_up", "stopped_sending_wall", "clock_rate", "timesync_rtt_ms",
             "csv", "tlog", "link", "codec"}  # link/codec: counts of what arrived until the app closed its socket
# (wall time); context_switches: the process's sleeps and preemptions


async def _hover(tmp_path: Path, name: str, *world: str) -> tuple[dict, list[dict]]:
    ardupilot = "ardupilot" in world
    async with start_vehicle("--seed", "5", *world) as emu:
        d = tmp_path / name
        d.mkdir()
        code, summary, err = await fly_subprocess(["--connect", emu.api_url, "--task", "hover", "--arm",
                                                   "--duration", "3", *(["--set-guid-options"] if ardupilot else [])],
                                                  d)
    assert code == 0, summary.get("exit_reason", err[-2000:])
    (path,) = d.glob("*.csv")
    with path.open() as f:
        rows = [{k: v for k, v in r.items() if k not in WALL_COLUMNS} for r in csv.DictReader(f)]
    return summary, rows


def _figures(summary: dict) -> dict:
    out = {k: v for k, v in summary.items() if k not in WALL_KEYS}
    if "binding" in out:  # the bound autopilot's address names the emulator's UDP port, chosen by the system
        out["binding"] = {k: v for k, v in out["binding"].items() if k != "bound"}
    # the link's URL in "waiting for the autopilot's heartbeat on ..." names that port too
    out["messages"] = [re.sub(r"127\.0\.0\.1:\d+", "127.0.0.1:PORT", m) for m in out.get("messages", [])]
    return out


@pytest.mark.parametrize("world", [IDEAL, (), ("--autopilot", "ardupilot")],
                         ids=["ideal", "realistic", "ardupilot-realistic"])
async def test_two_lockstep_hovers_with_one_seed_are_the_same_flight(tmp_path, world):
    (a, rows_a), (b, rows_b) = await asyncio.gather(_hover(tmp_path, "a", *world), _hover(tmp_path, "b", *world))
    print({k: (a.get(k), b.get(k)) for k in ("cycles", "position_error_max_m", "position_error_rms_m", "phases")})
    assert a["exit_reason"] == b["exit_reason"] == "duration 3 s reached"
    assert [p for _, p in a["phases"]] == ["takeoff", "hold"]
    assert len(rows_a) == len(rows_b) > 500
    for i, (ra, rb) in enumerate(zip(rows_a, rows_b, strict=True)):
        assert ra == rb, f"row {i} differs: { {k: (ra[k], rb[k]) for k in ra if ra[k] != rb[k]} }"
    fa, fb = _figures(a), _figures(b)
    assert fa == fb, {k: (fa.get(k), fb.get(k)) for k in fa.keys() | fb.keys() if fa.get(k) != fb.get(k)}
    assert a["missed_cycles"] == 0
    # the clean world holds within 5 cm; the realistic one (PX4's GPS-aided estimate, docs/realworld.md) within 1 m
    assert max(a["position_error_max_m"], b["position_error_max_m"]) < (0.05 if world == IDEAL else
                                                                        0.15 if world else 1.0)
