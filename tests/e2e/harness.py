"""Run the real emulator (``python -m sim``) as a subprocess on loopback, and the app against it.

* :func:`start_emulator` waits for the one ``EMULATOR READY {json}`` line (no sleeps), returns its ports. The
  emulator and the app run at the same CPU priority: a favoured emulator (nice -5, tried once) preempted the app
  on a shared core and lengthened the link delay of the roll-impulse flights from 0-10 ms to 21-28 ms.
* :class:`Truth` listens to the emulator's truth link (DEBUG_FLOAT_ARRAY "TRUTH") and records the true state.
* :func:`fly` builds the app's configuration from ``offboard fly`` arguments and runs it in-process.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import sys
from collections.abc import AsyncIterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from offboard.cli.fly import make_app
from offboard.config.fly import add_config_arguments, build_config
from offboard.flight.supervisor import FlightSupervisor
from offboard.link.mavlink import MavlinkConnection, open_mavlink

ROOT = Path(__file__).resolve().parents[2]
EMU_CMD_CUT_LINK = 31010
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
PX4_HOLD_COMMAND = (MAV_CMD_DO_SET_MODE, 1, 4, 3)  # custom mode: PX4 AUTO.LOITER (Hold)
FORCE_DISARM_COMMAND = (MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)  # param2 21196: disarm even in the air


async def gcs_command(url: str, command: int, *params: float) -> None:
    """A ground station (system 255, component 190) on ``url``: one heartbeat, then COMMAND_LONG ``command``
    with ``params`` (the rest 0) to the autopilot (1, 1); the link is closed again (the answer is not awaited)."""
    gcs = await open_mavlink(url, 255, 190, lambda m, p: None)
    try:
        gcs.send(gcs.mav.heartbeat_encode(6, 8, 0, 0, 4))  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, active
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        gcs.send(gcs.mav.command_long_encode(1, 1, command, 0, *p))
    finally:
        gcs.close()


@dataclass
class Emulator:
    proc: asyncio.subprocess.Process
    ready: dict[str, Any]
    stderr: list[str] = field(default_factory=list)

    @property
    def api_url(self) -> str:
        return f"udpout://127.0.0.1:{self.ready['api_local_port']}"

    @property
    def truth_url(self) -> str:
        return f"udpout://127.0.0.1:{self.ready['truth_local_port']}"


@contextlib.asynccontextmanager
async def start_emulator(*args: str, timeout: float = 30.0) -> AsyncIterator[Emulator]:
    """``python -m sim --api udpin://127.0.0.1:0 --gcs none --truth udpin://127.0.0.1:0 ARGS``, until exit."""
    cmd = [sys.executable, "-m", "sim", "--api", "udpin://127.0.0.1:0", "--gcs", "none",
           "--truth", "udpin://127.0.0.1:0", *args]
    proc = await asyncio.create_subprocess_exec(*cmd, cwd=str(ROOT), stdout=asyncio.subprocess.PIPE,
                                                stderr=asyncio.subprocess.PIPE)
    emu: Emulator | None = None
    try:
        assert proc.stdout is not None
        while True:
            line = (await asyncio.wait_for(proc.stdout.readline(), timeout)).decode()
            if not line:
                err = (await proc.stderr.read()).decode() if proc.stderr else ""  # type: ignore[union-attr]
                raise RuntimeError(f"emulator exited before it was ready: {err[-2000:]}")
            if line.startswith("EMULATOR READY "):
                emu = Emulator(proc, json.loads(line[len("EMULATOR READY "):]))
                break
        yield emu
    finally:
        if proc.returncode is None:
            proc.terminate()
            try:
                await asyncio.wait_for(proc.wait(), 10.0)
            except TimeoutError:
                proc.kill()
                await proc.wait()


@dataclass
class TruthSample:
    t: float
    position: tuple[float, float, float]
    velocity: tuple[float, float, float]
    quaternion: tuple[float, float, float, float]
    rates: tuple[float, float, float]
    armed: bool
    landed: bool
    custom_mode: int
    contact_force_body: tuple[float, float, float]


class Truth:
    """Records the emulator's ground truth (DEBUG_FLOAT_ARRAY "TRUTH", array_id 2) from its truth link."""

    def __init__(self) -> None:
        self.samples: list[TruthSample] = []
        self.conn: MavlinkConnection | None = None

    async def open(self, url: str) -> None:
        self.conn = await open_mavlink(url, 1, 250, self._on)
        # the truth link is udpin on the emulator side: say hello so that it knows us
        self.conn.send(self.conn.mav.heartbeat_encode(6, 8, 0, 0, 4))

    def _on(self, msg: Any, peer: Any) -> None:
        if msg.get_type() != "DEBUG_FLOAT_ARRAY":
            return
        name = msg.name if isinstance(msg.name, str) else msg.name.decode()
        if name.rstrip("\x00") != "TRUTH":
            return
        d = list(msg.data)
        self.samples.append(TruthSample(
            msg.time_usec * 1e-6, (d[0], d[1], d[2]), (d[3], d[4], d[5]), (d[6], d[7], d[8], d[9]),
            (d[10], d[11], d[12]), d[13] > 0.5, d[14] > 0.5, int(d[15]), (d[18], d[19], d[20])))

    async def until_time(self, t: float, timeout: float = 30.0) -> None:
        """Wait until a truth sample at simulated time >= ``t`` [s] has arrived (at most ``timeout`` wall s)."""
        async def wait() -> None:
            while not self.samples or self.samples[-1].t < t:
                await asyncio.sleep(0.02)

        await asyncio.wait_for(wait(), timeout)

    def cut_link(self, link_index: int, seconds: float) -> None:
        """Ask the emulator to cut one of its links (0 api, 1 gcs) for ``seconds`` of simulated time."""
        assert self.conn is not None
        self.conn.send(self.conn.mav.command_long_encode(1, 1, EMU_CMD_CUT_LINK, 0, link_index, seconds,
                                                         0, 0, 0, 0, 0))

    def close(self) -> None:
        if self.conn is not None:
            self.conn.close()

    def euler(self, s: TruthSample) -> tuple[float, float, float]:
        w, x, y, z = s.quaternion
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        return roll, pitch, yaw


async def fly_subprocess(argv: Sequence[str], log_dir: Path, timeout: float = 300.0) -> tuple[int, dict, str]:
    """Run ``offboard fly ARGV`` as its own process (as on a companion computer); (exit code, summary, stderr)."""
    summary = log_dir / "summary.json"
    cmd = [sys.executable, "-m", "offboard.cli", "fly", *argv, "--log-dir", str(log_dir), "--no-status",
           "--summary-json", str(summary)]
    proc = await asyncio.create_subprocess_exec(*cmd, cwd=str(ROOT), stdout=asyncio.subprocess.PIPE,
                                                stderr=asyncio.subprocess.PIPE)
    try:
        _, err = await asyncio.wait_for(proc.communicate(), timeout)
    except TimeoutError:
        proc.kill()
        await proc.wait()
        raise
    doc = json.loads(summary.read_text()) if summary.exists() else {}
    return int(proc.returncode or 0), doc, err.decode()


def app_for(argv: Sequence[str], log_dir: Path) -> FlightSupervisor:
    """An app configured exactly as ``offboard fly ARGV --log-dir LOG_DIR --no-status`` would be."""
    p = argparse.ArgumentParser()
    add_config_arguments(p)
    ns = p.parse_args([*argv, "--log-dir", str(log_dir), "--no-status"])
    return make_app(build_config(ns), out=sys.stderr)
