"""The one emulator harness of the tests: run the real emulator (``python -m sim``) as its own process on
loopback, talk MAVLink to it, record its ground truth, and run the app against it. Emulator and app processes are
forked from a pre-imported fork server (tests/prefork.py: the same program, without 0.3 CPU-s of imports each).

* :func:`start_emulator` waits for the one ``EMULATOR READY {json}`` line (no sleeps), yields its ports. The
  emulator and the app run at the same CPU priority: a favoured emulator (nice -5, tried once) preempted the app
  on a shared core and lengthened the link delay of the roll-impulse flights from 0-10 ms to 21-28 ms.
* :class:`Client` is a raw MAVLink client (our link layer) whose every message can be awaited;
  :func:`gcs_command` is a one-shot ground station; :func:`read_until` scans a console tool's output.
* :class:`Truth` records the emulator's truth link (DEBUG_FLOAT_ARRAY "TRUTH"): every sample, the latest as a
  dict, waits on it, the EMUSTATS counters and the link-cut command.
* :func:`app_for` builds the app from ``offboard fly`` arguments (in-process); :func:`fly_subprocess` runs it as
  its own process.
* The mode numbers come from :mod:`offboard.link.mavlink` (``PX4_HOLD``, :func:`set_mode_command`), never typed
  by hand.

No sleeps: every wait is on a message (or a line) with a generous wall-clock timeout; assertions are on
simulated time and physical quantities.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import os
import socket
import sys
from collections.abc import AsyncIterator, Awaitable, Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from offboard.cli.fly import make_app
from offboard.config.fly import add_config_arguments, build_config
from offboard.flight.supervisor import FlightSupervisor
from offboard.link.mavlink import ARDUCOPTER_MODES, PX4_MODES, MavlinkConnection, open_mavlink, px4_custom_mode
from sim.emulator.defs import EMU_CMD_CUT_LINK, STATS_ORDER
from tests.prefork import ForkedProcess, spawn_module

ROOT = Path(__file__).resolve().parents[2]
WALL_TIMEOUT = 60.0  # s of wall time for any one wait
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400
PX4_HOLD = px4_custom_mode("AUTO.LOITER")  # HEARTBEAT custom_mode of PX4 Hold
PX4_OFFBOARD = px4_custom_mode("OFFBOARD")


def set_mode_command(name: str, autopilot: str = "px4") -> tuple[int, ...]:
    """(command, params …) of MAV_CMD_DO_SET_MODE to mode ``name`` with the custom-mode flag: PX4 (main, sub) of
    ``PX4_MODES``, ArduPilot the number of ``ARDUCOPTER_MODES``; KeyError for an unknown name."""
    if autopilot == "px4":
        return (MAV_CMD_DO_SET_MODE, 1, *PX4_MODES[name])
    return (MAV_CMD_DO_SET_MODE, 1, ARDUCOPTER_MODES[name])


PX4_HOLD_COMMAND = set_mode_command("AUTO.LOITER")
FORCE_DISARM_COMMAND = (MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)  # param2 21196: disarm even in the air


# ------------------------------------------------------------------------------------------------ the emulator
@dataclass
class Emulator:
    """A running emulator subprocess: ``ready`` is its ``EMULATOR READY`` information, ``stderr`` its lines."""

    proc: asyncio.subprocess.Process | ForkedProcess
    ready: dict[str, Any]
    stderr: list[str] = field(default_factory=list)

    @property
    def api_url(self) -> str:
        return f"udpout://127.0.0.1:{self.ready['api_local_port']}"

    @property
    def gcs_url(self) -> str:
        return f"udpout://127.0.0.1:{self.ready['gcs_local_port']}"

    @property
    def truth_url(self) -> str:
        """The client end of the truth link: ``tcpout`` to a ``tcpin`` truth (the default, lossless), else
        ``udpout``."""
        scheme = "tcpout" if str(self.ready.get("truth", "")).startswith("tcpin") else "udpout"
        return f"{scheme}://127.0.0.1:{self.ready['truth_local_port']}"


async def _pump_stderr(proc: asyncio.subprocess.Process | ForkedProcess, sink: list[str]) -> None:
    assert proc.stderr is not None
    while True:
        line = await proc.stderr.readline()
        if not line:
            return
        sink.append(line.decode(errors="replace"))


def _named(args: Sequence[str], option: str) -> bool:
    return any(a == option or a.startswith(option + "=") for a in args)


@contextlib.asynccontextmanager
async def start_emulator(*args: str, truth: bool = True, timeout: float = WALL_TIMEOUT) -> AsyncIterator[Emulator]:
    """``python -m sim ARGS`` until the block exits; yields the :class:`Emulator` once it is ready.

    The links ARGS does not name get loopback defaults: ``--api udpin://127.0.0.1:0``, ``--gcs none`` and (unless
    ``truth=False``) ``--truth tcpin://127.0.0.1:0``. The truth link is TCP so that no sample is lost: a lockstep
    emulator runs as fast as the app answers, not as fast as the test process reads, and a test process
    descheduled for half a second on a loaded machine overflowed a UDP receive buffer (3255 truth datagrams lost
    in one flight, measured; a rise time taken across the gap came out 20 % slow in CI). The emulator's stderr is
    collected; its tail is printed when the block fails.
    """
    defaults = [("--api", "udpin://127.0.0.1:0"), ("--gcs", "none")]
    if truth:
        defaults.append(("--truth", "tcpin://127.0.0.1:0"))
    argv = [*(x for o, v in defaults if not _named(args, o) for x in (o, v)), *args]
    proc = await spawn_module("sim", argv, cwd=ROOT, env=dict(os.environ, PYTHONUNBUFFERED="1"))
    errs: list[str] = []
    pump = asyncio.create_task(_pump_stderr(proc, errs))
    try:
        assert proc.stdout is not None
        while True:
            line = (await asyncio.wait_for(proc.stdout.readline(), timeout)).decode()
            if not line:
                await proc.wait()
                await pump
                raise RuntimeError(f"emulator exited with {proc.returncode} before it was ready: "
                                   f"{''.join(errs)[-2000:]}")
            if line.startswith("EMULATOR READY "):
                ready = json.loads(line[len("EMULATOR READY "):])
                break
        try:
            yield Emulator(proc, ready, errs)
        except BaseException:
            print("emulator stderr:\n" + "".join(errs[-40:]))
            raise
    finally:
        if proc.returncode is None:
            proc.terminate()
            try:
                await asyncio.wait_for(proc.wait(), 10.0)
            except TimeoutError:
                proc.kill()
                await proc.wait()
        pump.cancel()


LOCKSTEP_FREE_RUN = "10"  # --speedup outside lockstep (boot, preparation, after a timeout): not a flood of telemetry
# s of wall time one lockstep wait may last: a loaded 2-core machine deschedules an app for more than the default
# 1 s (a timeout then free-runs the emulator and the flight is no longer the same). An app that leaves says so
# (LOCKSTEP_RELEASE_COMMAND as it closes its link), so the emulator free-runs at once; only an app killed without
# closing (a test of a dead app) makes it wait this long once
LOCKSTEP_TIMEOUT = "3"


def lockstep(args: tuple[str, ...]) -> tuple[str, ...]:
    """Emulator ARGS for a flight of the app in lockstep from boot (``--lockstep-at-boot``: simulated time waits for
    the app, which answers every ATTITUDE with ``--lockstep``; free-running at :data:`LOCKSTEP_FREE_RUN` only after
    a timeout, e.g. once the app has left): any ``--speedup`` given is dropped. The app keeps its timers on the
    vehicle clock, so the flight — physics and the sequence of commands — repeats bit for bit, whatever the wall
    clock and the machine's load (docs/lockstep.md)."""
    out: list[str] = []
    it = iter(args)
    for a in it:
        if a == "--speedup":
            next(it, None)
        elif not a.startswith("--speedup="):
            out.append(a)
    return ("--lockstep-at-boot", "--speedup", LOCKSTEP_FREE_RUN, "--lockstep-timeout", LOCKSTEP_TIMEOUT, *out)


def zenoh_endpoint() -> str:
    """A loopback Zenoh endpoint on a free TCP port, for one flight's router (the app) and client (the emulator's
    PX4): ``tcp/127.0.0.1:<port>`` (zenoh takes no port 0, so a free one is found by binding and closing)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


ZENOH_PX4 = ("--autopilot", "px4", "--px4-version", "main")
"""Emulator ARGS of the PX4 personality with the Zenoh bridge (PX4 main); with ``--zenoh`` :func:`zenoh_endpoint`."""


LOCKSTEP_LINK_SILENCE = "0.5"  # s: the app's lost-link limit against a lockstep emulator (see start_vehicle)
_LOCKSTEP_URLS: set[str] = set()


IDEAL = ("--ideal",)
"""Emulator ARGS of the clean world (exact estimate, no jitter, a rate loop without dead time): only for the
paper-like flights whose figures assume it (docs/realworld.md); every other flight flies the realistic default."""
IDEAL_VEHICLE = ("--vehicle", "config/vehicles/quad_x_ideal.toml")
"""App ARGS of the vehicle file that matches the ideal world's rate loop (its 63 % rise times, no dead time)."""


@contextlib.asynccontextmanager
async def start_vehicle(*args: str, realtime: str | None = None, **kw: Any) -> AsyncIterator[Emulator]:
    """:func:`start_emulator` for a flight of the app: in lockstep (:func:`lockstep`) unless ``realtime`` says why
    the test's subject is real time (pauses of processes, MAVSDK's wall-clock resend, …); then ARGS as given.

    A lockstep emulator's telemetry pauses whenever its process is descheduled (it waits for the app, and the app
    for it), which a loaded 2-core machine does for more than the app's 50–150 ms lost-link limit: :func:`app_for`
    and :func:`fly_subprocess` give an app connected to it ``--link-silence`` :data:`LOCKSTEP_LINK_SILENCE`."""
    async with start_emulator(*(args if realtime else lockstep(args)), **kw) as emu:
        url = emu.api_url
        if not realtime:
            _LOCKSTEP_URLS.add(url)
        try:
            yield emu
        finally:
            _LOCKSTEP_URLS.discard(url)


def lockstep_app_args(argv: Sequence[str]) -> list[str]:
    """``argv`` of an app, with ``--lockstep`` and ``--link-silence`` when its ``--connect`` names a lockstep
    emulator (the MAVSDK backend cannot answer every ATTITUDE: it gets the silence limit only)."""
    argv = list(argv)
    if "--connect" in argv and argv[argv.index("--connect") + 1] in _LOCKSTEP_URLS:
        if "--link-silence" not in argv:
            argv += ["--link-silence", LOCKSTEP_LINK_SILENCE]
        if "mavsdk" not in argv and "--backend=mavsdk" not in argv and "--lockstep" not in argv:
            argv.append("--lockstep")
    return argv


# ------------------------------------------------------------------------------------------------ MAVLink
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


# ------------------------------------------------------------------------------------------------ the truth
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


def _is_truth(m: Any) -> bool:
    return m.get_type() == "DEBUG_FLOAT_ARRAY" and m.array_id == 2


class Truth:
    """The emulator's truth link (DEBUG_FLOAT_ARRAY "TRUTH", array_id 2; "EMUSTATS", array_id 3).

    Every TRUTH sample is kept in :attr:`samples` (:class:`TruthSample`); :meth:`now` and :meth:`wait` see them
    as dicts keyed by :attr:`FIELDS`. Open with ``await Truth.open(emu.truth_url)`` (it returns once the first
    sample has arrived).
    """

    FIELDS = ("x", "y", "z", "vx", "vy", "vz", "qw", "qx", "qy", "qz", "p", "q", "r", "armed", "landed",
              "custom_mode", "last_setpoint_time", "failsafe_time", "ftx", "fty", "ftz", "t")

    def __init__(self, client: Client) -> None:
        self.client = client
        self.samples: list[TruthSample] = []
        self.last: Any = None
        client.on_message = self._on

    @classmethod
    async def open(cls, url: str) -> Truth:
        c = await Client.open(url, 250, 250)
        c.send(c.mav.heartbeat_encode(6, 8, 0, 0, 0))  # the truth link is udpin on the emulator side: say hello
        t = cls(c)
        await c.wait(_is_truth)
        return t

    def _on(self, m: Any) -> None:
        if not _is_truth(m):
            return
        self.last = m
        d = m.data
        self.samples.append(TruthSample(
            m.time_usec * 1e-6, (d[0], d[1], d[2]), (d[3], d[4], d[5]), (d[6], d[7], d[8], d[9]),
            (d[10], d[11], d[12]), d[13] > 0.5, d[14] > 0.5, int(d[15]), (d[18], d[19], d[20])))

    def _as_dict(self, m: Any) -> dict[str, float]:
        return dict(zip(self.FIELDS, m.data[: len(self.FIELDS)], strict=True))

    def now(self) -> dict[str, float]:
        """The latest TRUTH sample."""
        return self._as_dict(self.last)

    async def wait(self, pred: Callable[[dict[str, float]], bool], timeout: float = WALL_TIMEOUT) -> dict[str, float]:
        """The next TRUTH sample for which ``pred`` holds."""
        m = await self.client.wait(lambda m: _is_truth(m) and pred(self._as_dict(m)), timeout)
        return self._as_dict(m)

    async def until_time(self, t: float, timeout: float = 30.0) -> None:
        """Wait until a truth sample at simulated time >= ``t`` [s] has arrived (at most ``timeout`` wall s)."""
        if self.samples and self.samples[-1].t >= t:
            return
        await self.client.wait(lambda m: _is_truth(m) and m.time_usec * 1e-6 >= t, timeout)

    async def until_after(self, pred: Callable[[dict[str, float]], bool], delay: float,
                          timeout: float = WALL_TIMEOUT) -> None:
        """Wait for the next TRUTH sample for which ``pred`` holds, then until ``delay`` [s] of simulated time past it.

        Meant as :func:`fly_subprocess`'s ``stop`` once a test has read all it measures (an event of the flight,
        e.g. a step's response crossing half its amplitude, plus the rest the figures need). If either wait takes
        more than ``timeout`` s of wall time this never returns: the flight then flies to its own end, as it did
        without a stop, and the test reads the same figures."""
        try:
            m = await self.client.wait(lambda m: _is_truth(m) and pred(self._as_dict(m)), timeout)
            await self.until_time(m.time_usec * 1e-6 + delay, timeout)
        except TimeoutError:
            await asyncio.get_running_loop().create_future()  # cancelled by fly_subprocess when the flight ends

    async def stats(self) -> dict[str, float]:
        """The next EMUSTATS counters, by name."""
        m = await self.client.wait(lambda m: m.get_type() == "DEBUG_FLOAT_ARRAY" and m.array_id == 3)
        return dict(zip(STATS_ORDER, m.data, strict=False))

    async def cut(self, link_index: int, seconds: float) -> int:
        """Have the emulator cut one of its links (0 api, 1 gcs) for ``seconds`` of simulated time; the ACK."""
        return await self.client.command(EMU_CMD_CUT_LINK, link_index, seconds)

    def lost(self) -> int:
        """Samples missing from :attr:`samples`: the emulator sends one every 1/``--truth-rate`` s of simulated
        time, so a step between consecutive samples longer than 1.5 of the usual (median) one is a gap."""
        t = np.array([s.t for s in self.samples])
        if t.size < 3:
            return 0
        dt = np.diff(t)
        period = float(np.median(dt))
        gaps = dt[dt > 1.5 * period]
        return int(np.sum(np.rint(gaps / period) - 1)) if period > 0 else 0

    def close(self) -> None:
        """Close the link; the samples stay. A lost sample (see :meth:`lost`) is an error: every figure a test takes
        from :attr:`samples` assumes the record is whole."""
        self.client.close()
        n = self.lost()
        assert n == 0, (f"{n} truth samples were lost: the record the test measures is not whole (a UDP truth "
                        "link read by a descheduled test process; the default tcpin one cannot lose them)")

    @staticmethod
    def euler(s: TruthSample) -> tuple[float, float, float]:
        """ZYX Euler angles (φ, θ, ψ) [rad] of a sample."""
        w, x, y, z = s.quaternion
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        return roll, pitch, yaw


def tilt_deg(s: dict[str, float]) -> float:
    """Tilt [deg] of the body z axis from vertical, from a TRUTH dict."""
    qx, qy = s["qx"], s["qy"]
    c = 1.0 - 2.0 * (qx * qx + qy * qy)
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


def speed(s: dict[str, float]) -> float:
    """Speed [m/s] from a TRUTH dict."""
    return math.sqrt(s["vx"] ** 2 + s["vy"] ** 2 + s["vz"] ** 2)


# ------------------------------------------------------------------------------------------------ the app
async def fly_subprocess(argv: Sequence[str], log_dir: Path, timeout: float = 300.0,
                         stop: Awaitable[Any] | None = None) -> tuple[int, dict, str]:
    """Run ``offboard fly ARGV`` as its own process (as on a companion computer); (exit code, summary, stderr).

    ``stop``: once it is done (e.g. :meth:`Truth.until_time` past what the test measures) the app gets SIGTERM and
    leaves as on Ctrl-C (exit 0, "interrupted (SIGTERM)"); a flight that ends first cancels it."""
    summary = log_dir / "summary.json"
    proc = await spawn_module("offboard.cli", ["fly", *lockstep_app_args(argv), "--log-dir", str(log_dir),
                                               "--no-status", "--summary-json", str(summary)], cwd=ROOT)

    async def stopper() -> None:
        assert stop is not None
        await stop
        proc.terminate()

    stopping = asyncio.ensure_future(stopper()) if stop is not None else None
    try:
        _, err = await asyncio.wait_for(proc.communicate(), timeout)
    except TimeoutError:
        proc.kill()
        await proc.wait()
        raise
    finally:
        if stopping is not None:
            if not stopping.done():
                stopping.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await stopping
    doc = json.loads(summary.read_text()) if summary.exists() else {}
    return int(proc.returncode or 0), doc, err.decode()


def app_for(argv: Sequence[str], log_dir: Path) -> FlightSupervisor:
    """An app configured exactly as ``offboard fly ARGV --log-dir LOG_DIR --no-status`` would be."""
    p = argparse.ArgumentParser()
    add_config_arguments(p)
    ns = p.parse_args([*lockstep_app_args(argv), "--log-dir", str(log_dir), "--no-status"])
    return make_app(build_config(ns), out=sys.stderr)


async def fly_slide(log_dir: Path, world: str | None, realistic: str | None = None, seed: int = 1,
                    extra: Sequence[str] = ()) -> tuple[FlightSupervisor, int, Truth]:
    """``--task slide --wrench sensor`` in process against a lockstep emulator with ``world`` (None: no ceiling):
    the ideal world (the paper's Sec. V contact task, with tests/e2e/worlds/slide_ideal_task.toml's pitch
    integral), or the realistic world of the autopilot ``realistic`` ("px4", "ardupilot") at ``seed``; ``extra``
    more app arguments. Returns (app, exit code, truth)."""
    emu_args = ["--world", world] if world else []
    if realistic is None:
        emu_args = [*IDEAL, *emu_args]
        app_args = [*IDEAL_VEHICLE, "--task-file", "tests/e2e/worlds/slide_ideal_task.toml"]
    else:
        emu_args = ["--autopilot", realistic, "--seed", str(seed), *emu_args]
        app_args = ["--set-guid-options"] if realistic == "ardupilot" else []
    async with start_vehicle(*emu_args) as emu:
        truth = await Truth.open(emu.truth_url)
        app = app_for(["--connect", emu.api_url, "--task", "slide", "--wrench", "sensor", "--arm", *app_args,
                       "--desired", "config/desired/slide.toml", *extra], log_dir)
        code = await app.run()
        truth.close()
    return app, code, truth
