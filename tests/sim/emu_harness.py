"""Test harness: start ``python -m sim`` as a subprocess, wait for its ready line, talk MAVLink to it.

No sleeps: every wait is on a message (or the ready line) with a generous wall-clock timeout; assertions are on
simulated time and physical quantities.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import sys
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from offboard.link.mavlink import MavlinkConnection, open_mavlink

ROOT = Path(__file__).resolve().parents[2]
WALL_TIMEOUT = 60.0


@dataclass
class Emu:
    """A running emulator subprocess and its ready information."""

    proc: asyncio.subprocess.Process
    info: dict[str, Any]
    stderr_lines: list[str] = field(default_factory=list)


async def _pump_stderr(proc: asyncio.subprocess.Process, sink: list[str]) -> None:
    assert proc.stderr is not None
    while True:
        line = await proc.stderr.readline()
        if not line:
            return
        sink.append(line.decode(errors="replace"))


@contextlib.asynccontextmanager
async def emulator(*args: str) -> AsyncIterator[Emu]:
    """Start the emulator with ``args`` (add ``--api``/``--gcs``/``--truth`` yourself); yields :class:`Emu`."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = await asyncio.create_subprocess_exec(
        sys.executable, "-m", "sim", *args, cwd=str(ROOT), env=env,
        stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE,
    )
    errs: list[str] = []
    pump = asyncio.create_task(_pump_stderr(proc, errs))
    try:
        assert proc.stdout is not None
        while True:
            line = await asyncio.wait_for(proc.stdout.readline(), WALL_TIMEOUT)
            if not line:
                await proc.wait()
                raise RuntimeError(f"emulator exited with {proc.returncode}: {''.join(errs)}")
            text = line.decode()
            if text.startswith("EMULATOR READY "):
                info = json.loads(text[len("EMULATOR READY "):])
                break
        try:
            yield Emu(proc, info, errs)
        except BaseException:
            print("emulator stderr:\n" + "".join(errs[-40:]))
            raise
    finally:
        if proc.returncode is None:
            proc.terminate()
            try:
                await asyncio.wait_for(proc.wait(), 10)
            except TimeoutError:
                proc.kill()
                await proc.wait()
        pump.cancel()


class Client:
    """A raw pymavlink client (our link layer) that queues every message for awaiting."""

    def __init__(self) -> None:
        self.conn: MavlinkConnection | None = None
        self.messages: list[Any] = []
        self.latest: dict[str, Any] = {}
        self._waiters: list[tuple[Callable[[Any], bool], asyncio.Future]] = []
        self.on_message: Callable[[Any], None] | None = None
        self.keep = False
        self.autopilot: int | None = None  # MAV_AUTOPILOT of the vehicle's HEARTBEAT (12 PX4, 3 ArduPilot)

    @classmethod
    async def open(cls, url: str, sysid: int = 245, compid: int = 190, keep: bool = False) -> Client:
        c = cls()
        c.keep = keep
        c.conn = await open_mavlink(url, sysid, compid, c._on)
        return c

    def _on(self, msg: Any, peer: Any) -> None:
        t = msg.get_type()
        self.latest[t] = msg
        if t == "HEARTBEAT" and msg.get_srcComponent() == 1:
            self.autopilot = msg.autopilot
        if self.keep:
            self.messages.append(msg)
        if self.on_message is not None:
            self.on_message(msg)
        for pred, fut in list(self._waiters):
            if not fut.done() and pred(msg):
                fut.set_result(msg)
                self._waiters.remove((pred, fut))

    def expect(self, pred: Callable[[Any], bool] | str, timeout: float = WALL_TIMEOUT) -> asyncio.Task:
        """Register a waiter now (before sending what triggers it); await the returned task later."""
        if isinstance(pred, str):
            name = pred
            pred = lambda m: m.get_type() == name  # noqa: E731
        fut: asyncio.Future = asyncio.get_running_loop().create_future()
        entry = (pred, fut)
        self._waiters.append(entry)

        async def waiting() -> Any:
            try:
                return await asyncio.wait_for(fut, timeout)
            finally:
                if entry in self._waiters:
                    self._waiters.remove(entry)

        return asyncio.ensure_future(waiting())

    async def wait(self, pred: Callable[[Any], bool] | str, timeout: float = WALL_TIMEOUT) -> Any:
        return await self.expect(pred, timeout)

    @property
    def mav(self) -> Any:
        return self.conn.mav  # type: ignore[union-attr]

    def send(self, msg: Any) -> None:
        self.conn.send(msg)  # type: ignore[union-attr]

    async def command(self, cmd: int, *params: float, timeout: float = WALL_TIMEOUT) -> int:
        """COMMAND_LONG to sysid 1 / compid 1; returns the ACK result."""
        p = list(params) + [0.0] * (7 - len(params))
        # Like MAVSDK: resend (confirmation counter +1) when no ACK came within a second (UDP may drop).
        # PX4 sends each COMMAND_ACK twice: take both, so that the duplicate is not read as the next command's answer.
        acks = 2 if self.autopilot == 12 else 1
        for confirmation in range(int(timeout)):
            seen: list[Any] = []

            def pred(m: Any, seen: list[Any] = seen) -> bool:
                if m.get_type() == "COMMAND_ACK" and m.command == cmd:
                    seen.append(m)
                return len(seen) >= acks

            task = self.expect(pred, 1.0)
            self.send(self.mav.command_long_encode(1, 1, cmd, min(confirmation, 255), *p))
            try:
                return int((await task).result)
            except TimeoutError:
                if seen:  # the duplicate was lost: the first ACK is the answer
                    return int(seen[0].result)
                continue
        raise TimeoutError(f"no COMMAND_ACK for command {cmd}")

    def sim_time(self) -> float:
        """Latest simulated time seen [s] (from ATTITUDE / truth)."""
        a = self.latest.get("ATTITUDE")
        return a.time_boot_ms / 1000.0 if a is not None else 0.0

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()


class Truth:
    """The emulator's truth link: latest TRUTH and EMUSTATS arrays."""

    FIELDS = ("x", "y", "z", "vx", "vy", "vz", "qw", "qx", "qy", "qz", "p", "q", "r", "armed", "landed",
              "custom_mode", "last_setpoint_time", "failsafe_time", "ftx", "fty", "ftz", "t")

    def __init__(self, client: Client) -> None:
        self.client = client
        self.last: Any = None
        client.on_message = self._on

    def _on(self, m: Any) -> None:
        if m.get_type() == "DEBUG_FLOAT_ARRAY" and m.array_id == 2:
            self.last = m

    @classmethod
    async def open(cls, port: int) -> Truth:
        c = await Client.open(f"udpout://127.0.0.1:{port}", 250, 250)
        c.send(c.mav.heartbeat_encode(6, 8, 0, 0, 0))  # register as a peer of the udpin truth link
        t = cls(c)
        await c.wait(lambda m: m.get_type() == "DEBUG_FLOAT_ARRAY" and m.array_id == 2)
        return t

    def now(self) -> dict[str, float]:
        m = self.last
        return dict(zip(self.FIELDS, m.data[: len(self.FIELDS)], strict=True))

    async def wait(self, pred: Callable[[dict[str, float]], bool], timeout: float = WALL_TIMEOUT) -> dict[str, float]:
        def p(m: Any) -> bool:
            return m.get_type() == "DEBUG_FLOAT_ARRAY" and m.array_id == 2 and pred(
                dict(zip(self.FIELDS, m.data[: len(self.FIELDS)], strict=True)))
        m = await self.client.wait(p, timeout)
        return dict(zip(self.FIELDS, m.data[: len(self.FIELDS)], strict=True))

    async def stats(self) -> dict[str, float]:
        from sim.emulator import Emulator

        m = await self.client.wait(lambda m: m.get_type() == "DEBUG_FLOAT_ARRAY" and m.array_id == 3)
        return dict(zip(Emulator.STATS_ORDER, m.data, strict=False))

    async def cut(self, link_index: int, seconds: float) -> int:
        return await self.client.command(31010, link_index, seconds)

    def close(self) -> None:
        self.client.close()


def tilt_deg(s: dict[str, float]) -> float:
    """Tilt [deg] of the body z axis from vertical, from a TRUTH dict."""
    qx, qy = s["qx"], s["qy"]
    c = 1.0 - 2.0 * (qx * qx + qy * qy)
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def speed(s: dict[str, float]) -> float:
    return math.sqrt(s["vx"] ** 2 + s["vy"] ** 2 + s["vz"] ** 2)


async def read_until(proc: asyncio.subprocess.Process, needle: bytes, seen: list[bytes],
                     timeout: float = WALL_TIMEOUT) -> bytes:
    """Read ``proc``'s stdout line by line (each kept in ``seen``) until one contains ``needle``; return it.

    For console tools such as MAVProxy: fails if the process exits first (with what it printed) or after
    ``timeout`` wall seconds.
    """
    async def scan() -> bytes:
        assert proc.stdout is not None
        while True:
            line = await proc.stdout.readline()
            if not line:
                raise RuntimeError("process exited: " + b"".join(seen).decode(errors="replace"))
            seen.append(line)
            if needle in line:
                return line
    return await asyncio.wait_for(scan(), timeout)
