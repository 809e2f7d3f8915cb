"""MAVProxy (from PyPI, headless: commands on a stdin pipe) connects and shows mode and arming.

Install for this test: ``pip install --no-deps mavproxy pynmeagps defusedxml`` (MAVProxy's wheel otherwise pulls
in vtk, opencv and matplotlib). Skipped when MAVProxy is not importable.
"""

from __future__ import annotations

import asyncio
import sys

import pytest

from tests.e2e.harness import read_until, start_emulator

pytest.importorskip("MAVProxy", reason="MAVProxy not installed: pip install --no-deps mavproxy pynmeagps defusedxml")
pytestmark = [pytest.mark.e2e, pytest.mark.wall_time("MAVProxy runs in wall time")]


@pytest.mark.parametrize(("autopilot", "mode"), [("px4", b"Mode LOITER"), ("ardupilot", b"STABILIZE")])
async def test_mavproxy_shows_mode_and_arming(autopilot: str, mode: bytes, tmp_path) -> None:
    # the emulator binds port 0 (no free-port race) and reports it; MAVProxy connects to it
    async with start_emulator("--autopilot", autopilot, "--api", "udpin://127.0.0.1:0", "--gcs", "none",
                              "--speedup", "1", truth=False) as emu:
        port = emu.ready["api_local_port"]
        proc = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpout:127.0.0.1:{port}", "--nowait",
            cwd=str(tmp_path), stdin=asyncio.subprocess.PIPE, stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.STDOUT)
        seen: list[bytes] = []
        try:
            await read_until(proc, b"online system 1", seen)
            await read_until(proc, mode, seen)
            proc.stdin.write(b"arm throttle\n")  # type: ignore[union-attr]
            await proc.stdin.drain()  # type: ignore[union-attr]
            await read_until(proc, b"ARMED", seen)
            assert any(b"ARM_DISARM: ACCEPTED" in line for line in seen)
        finally:
            if proc.returncode is None:
                proc.kill()  # MAVProxy's SIGTERM handler waits for its threads; nothing to flush here
                await proc.wait()
