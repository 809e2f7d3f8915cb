"""The tests' fork server (tests/prefork.py): a forked start behaves as ``python -m MODULE`` does."""

from __future__ import annotations

import asyncio
import os
import signal

import pytest

from tests.e2e.harness import ROOT
from tests.prefork import ENV_SWITCH, ForkedProcess, spawn_module

WALL = 30.0  # s of wall time for any one wait


async def _run(module: str, args: list[str], forked: bool, monkeypatch) -> tuple[int, bytes, bytes, bool]:
    monkeypatch.setenv(ENV_SWITCH, "1" if forked else "0")
    proc = await spawn_module(module, args, cwd=ROOT)
    out, err = await asyncio.wait_for(proc.communicate(), WALL)
    assert proc.returncode is not None
    return proc.returncode, out, err, isinstance(proc, ForkedProcess)


@pytest.mark.parametrize("args", [["--help"], ["fly", "--no-such-option"], ["fly", "--task", "hover",
                                                                         "--vehicle", "no/such/vehicle.toml"]])
async def test_a_forked_app_prints_and_exits_as_a_new_interpreter_does(args, monkeypatch):
    forked = await _run("offboard.cli", args, True, monkeypatch)
    fresh = await _run("offboard.cli", args, False, monkeypatch)
    assert forked[3] and not fresh[3]
    assert forked[:3] == fresh[:3]  # exit code, stdout, stderr: byte for byte
    assert (forked[0] == 0) == (args == ["--help"])


async def test_the_emulator_starts_reports_ready_and_ends_on_sigterm_as_a_subprocess_does(monkeypatch):
    codes = []
    for forked in (True, False):
        monkeypatch.setenv(ENV_SWITCH, "1" if forked else "0")
        proc = await spawn_module("sim", ["--api", "udpin://127.0.0.1:0", "--gcs", "none"], cwd=ROOT)
        assert isinstance(proc, ForkedProcess) == forked
        assert proc.stdout is not None
        line = await asyncio.wait_for(proc.stdout.readline(), WALL)
        while not line.startswith(b"EMULATOR READY"):
            assert line, "the emulator ended before its ready line"
            line = await asyncio.wait_for(proc.stdout.readline(), WALL)
        proc.terminate()
        codes.append(await asyncio.wait_for(proc.wait(), WALL))
    assert codes[0] == codes[1]


async def test_a_caller_that_goes_away_takes_its_child_with_it():
    proc = await spawn_module("sim", ["--api", "udpin://127.0.0.1:0", "--gcs", "none"], cwd=ROOT,
                              stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.DEVNULL)
    assert isinstance(proc, ForkedProcess)
    pidfd = os.pidfd_open(proc.pid)  # readable once the process has ended (it is not our child: no waitpid)
    try:
        loop = asyncio.get_running_loop()
        ended = loop.create_future()
        loop.add_reader(pidfd, lambda: ended.done() or ended.set_result(True))
        proc._conn.close()  # as when the test process dies
        assert await asyncio.wait_for(ended, WALL)
        loop.remove_reader(pidfd)
    finally:
        os.close(pidfd)


async def test_a_module_it_does_not_serve_is_an_ordinary_subprocess():
    proc = await spawn_module("json.tool", ["--help"], cwd=ROOT)
    out, _ = await asyncio.wait_for(proc.communicate(), WALL)
    assert not isinstance(proc, ForkedProcess) and proc.returncode == 0 and b"usage" in out


async def test_signals_reach_the_forked_child():
    proc = await spawn_module("sim", ["--api", "udpin://127.0.0.1:0", "--gcs", "none"], cwd=ROOT)
    assert isinstance(proc, ForkedProcess)
    proc.kill()
    assert await asyncio.wait_for(proc.wait(), WALL) == -signal.SIGKILL
