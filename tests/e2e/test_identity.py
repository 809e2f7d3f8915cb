"""Acceptance of the binding (issue: trust only the vehicle): another vehicle and a rogue sensor on the link.

A ground-station link of the emulator carries a second vehicle (system 2: heartbeats armed in another mode and
its own ATTITUDE / LOCAL_POSITION_NED / EXTENDED_SYS_STATE / HOME_POSITION / motor outputs, 1.8 m off) and a
rogue force/torque sensor (system 1, component 159); the emulator routes them to the app's link as a real
autopilot forwards other systems. The same-seed hover flies the same figures as without them and no CycleRecord
holds an input from them; the summary counts them. "The same figures": lockstep flights of the app repeat only
to about 0.02 m here (clean 2 s hovers of the fault matrix measured 0.028-0.046 m max error on a loaded machine),
so the two must agree to 0.03 m — against the 1.8 m the other vehicle's position would pull them — and both stay
within the hover bound; bit for bit equality with the traffic injected is what the fault matrix's replay cells
show (tests/faults/test_replay_cells.py).
"""

from __future__ import annotations

import asyncio
import contextlib
from pathlib import Path
from typing import Any

import pytest

from offboard.link.mavlink import px4_custom_mode
from tests.e2e.harness import Client, app_for, start_vehicle
from tests.faults.replays import Forger

pytestmark = pytest.mark.e2e

HOVER = ("--task", "hover", "--arm", "--duration", "2", "--altitude", "1", "--wrench", "sensor")


async def _rogues(gcs_url: str, stop: asyncio.Event) -> int:
    """System 2's telemetry and heartbeats and a sensor at (1, 159), about every 5 ms of wall time."""
    c = await Client.open(gcs_url, sysid=2, compid=1)
    f = Forger()
    sent = k = 0
    try:
        while not stop.is_set():
            t_ms = int(c.sim_time() * 1e3) + 50
            frames = [*f.telemetry(2, 1, t_ms), f.sensor(1, 159, t_ms * 1000)]
            if k % 20 == 0:
                frames.append(f.heartbeat(2, 1, px4_custom_mode("POSCTL")))
            for fr in frames:
                c.conn.send_frame(fr)  # type: ignore[union-attr]
            sent += len(frames)
            k += 1
            with contextlib.suppress(TimeoutError):  # paced by the stop event's wait, not a bare sleep
                await asyncio.wait_for(stop.wait(), 0.005)
    finally:
        c.close()
    return sent


async def _hover(tmp_path: Path, rogue: bool) -> tuple[Any, int, set[tuple[int, int, str]], int]:
    async with start_vehicle("--lockstep-at-boot", "--seed", "5", "--gcs", "udpin://127.0.0.1:0") as emu:
        app = app_for(["--connect", emu.api_url, *HOVER], tmp_path / ("rogue" if rogue else "clean"))
        sources: set[tuple[int, int, str]] = set()
        record = app.recorder.record

        def keep(res: Any, *a: Any, **kw: Any) -> Any:
            sources.update(s for s in res.sources if s is not None)
            return record(res, *a, **kw)

        app.recorder.record = keep  # type: ignore[method-assign]
        stop = asyncio.Event()
        flight = asyncio.ensure_future(app.run())
        sender = None
        if rogue:  # they appear in flight (a second autopilot before engaging is refused: tests/vehicle)
            while app.phase != "active" and not flight.done():
                await asyncio.wait([flight], timeout=0.01)
            sender = asyncio.ensure_future(_rogues(emu.gcs_url, stop))
        try:
            code = await flight
        finally:
            stop.set()
            sent = await sender if sender is not None else 0
    return app, code, sources, sent


async def test_another_vehicle_and_a_rogue_sensor_change_nothing(tmp_path):
    clean, code_a, src_a, _ = await _hover(tmp_path, rogue=False)
    dirty, code_b, src_b, sent = await _hover(tmp_path, rogue=True)
    a, b = clean.stats.summary(), dirty.stats.summary()
    assert code_a == code_b == 0, (a["exit_reason"], b["exit_reason"])
    assert a["exit_reason"] == b["exit_reason"] == "duration 2 s reached"
    assert [p for _, p in clean.stats.extra["phases"]] == [p for _, p in dirty.stats.extra["phases"]]
    print(f"position error max {a['position_error_max_m']:.4f} / {b['position_error_max_m']:.4f} m, rms "
          f"{a['position_error_rms_m']:.4f} / {b['position_error_rms_m']:.4f} m; rogue frames sent {sent}")
    # lockstep flights of one seed repeat bit for bit (docs/lockstep.md): the rogues change no figure at all
    for k in ("position_error_max_m", "position_error_rms_m", "truth_error_max_m", "truth_error_rms_m", "cycles"):
        assert b.get(k) == a.get(k), (k, a.get(k), b.get(k))
    assert 0.0 < a["position_error_max_m"] < 1.0  # m: a hover on the realistic world's GPS-grade estimate
    assert {(s, c) for s, c, _ in src_b} == {(s, c) for s, c, _ in src_a} == {(1, 1), (1, 158)}
    refused = dirty.stats.extra["binding"]["refused"]
    assert sent > 100 and refused.get("2/1", {}).get("LOCAL_POSITION_NED", 0) > 10
    assert refused.get("1/159", {}).get("DEBUG_FLOAT_ARRAY", 0) > 10
    assert refused["2/1"].get("HEARTBEAT", 0) >= 1
    assert dirty.stats.extra["binding"]["bound"].startswith("system 1 component 1")
