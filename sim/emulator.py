"""MAVLink 2 plant emulator: an emulated PX4 or ArduPilot flying the simulated quadrotor, on real sockets.

Run ``python -m sim --help`` (or ``offboard emulate --help``). Once serving it prints exactly one line::

    EMULATOR READY {"autopilot": "px4", "api": "udpout://127.0.0.1:14540", "api_local_port": 40123, ...}

naming every link's URL and bound local port, and flushes stdout: tests wait for it instead of sleeping.

Links (each a MAVSDK-style URL, :mod:`offboard.link.urls`):

* ``--api`` (default ``udpout://127.0.0.1:14540``, like PX4 SITL's onboard link) and ``--gcs`` (default
  ``udpout://127.0.0.1:14550``; ``none`` disables it). Both carry the vehicle (sysid 1, compid 1), several
  clients at once, and forward MAVLink between each other (a ground station on one reaches the app on the other).
* ``--truth URL`` (optional, e.g. ``tcpin://127.0.0.1:0``): the ground truth for tests and run summaries, never
  forwarded. Use TCP when the reader may be slower than the emulator (lockstep, ``--speedup max``): a UDP reader
  that is descheduled loses the datagrams its receive buffer cannot hold; TCP holds them. It streams
  DEBUG_FLOAT_ARRAY ``name="TRUTH"``, ``array_id=2`` at ``--truth-rate`` (default 50 Hz),
  ``time_usec`` = simulated time, data = [x, y, z (m, NED), vx, vy, vz (m/s, NED), qw, qx, qy, qz (body→world),
  p, q, r (rad/s, FRD), armed, landed, custom_mode, last_setpoint_time (s, NaN if none), failsafe_time (s, NaN
  if none), contact force on the tool tip fx, fy, fz (N, body FRD), sim time (s)] and ``name="EMUSTATS"``,
  ``array_id=3`` at 2 Hz with the counters of :meth:`Emulator.stats_vector`. A COMMAND_LONG MAV_CMD_USER_1
  (31010) on the truth link with param1 = link index (0 api, 1 gcs) and param2 = seconds cuts that link from now
  on (both ways) - a scheduled-at-run-time link loss. In-process users call :meth:`Emulator.truth`.

Force/torque sensor: DEBUG_FLOAT_ARRAY ``name="FT_SENSOR"``, ``array_id=1`` on the API link at ``--ft-rate``
(default 100 Hz, either personality), sent as its own component (sysid 1, compid 158 = MAV_COMP_ID_PERIPHERAL:
a device on the vehicle, not the autopilot, so ArduPilot's autopilot still sends only HEARTBEAT until asked).
It measures the ceiling contact and the world file's ``[[tool_wrench]]`` loads; see :mod:`sim.sensors` for the
frames. For ArduPilot, ``failsafe_time`` in
TRUTH is the moment GUID_TIMEOUT expired (it levels and holds altitude, staying in GUIDED).

Clock: the physics runs at ``--physics-hz`` (default 1000) and the autopilot loops every ``n_ctrl`` steps
(``--rate-loop-hz``, default 500); simulated time runs ``--speedup`` times faster than wall time (``max``: as
fast as the CPU allows). Every timestamp on the wire (time_boot_ms, time_usec, TIMESYNC) is simulated time.
In real-time mode the scheduler wakes every ``--tick`` seconds of wall time (default 0.004) and then steps the
elapsed time in one go: a message that arrives meanwhile waits up to ``tick × speedup`` of simulated time, a
latency a latency-sensitive test must count (or lower with ``--tick``). With ``--lockstep`` the scheduler
(:class:`sim.scheduler.Scheduler`) also waits, after each ATTITUDE on the API link, for the client's setpoint
stamped with its time (up to ``--lockstep-timeout`` of wall time) and applies it ``--client-delay`` later in
simulated time; see docs/lockstep.md.

Bad input (garbage, bad CRC, unknown ids: counted by the codec; another target system or component; NaN/Inf or
out-of-range setpoints and command parameters) is ignored or refused with COMMAND_ACK / STATUSTEXT and counted;
none of it reaches the physics.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import heapq
import json
import math
import random
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

from offboard.config.airframe import Airframe, load_airframe
from offboard.config.paths import config_dir
from offboard.link.mavlink import MavlinkCodec, open_mavlink
from offboard.link.signing import UNSIGNED_ALLOWED, SigningClock, load_key
from offboard.link.transport import Peer
from offboard.link.urls import parse_url
from offboard.physics.params import ParameterError
from sim.autopilot.ardupilot import ArduCopter
from sim.autopilot.core import Autopilot, BootProfile, Estimate
from sim.autopilot.px4 import PX4
from sim.contact import ToolContact
from sim.emulator_defs import (  # noqa: F401  (re-exported)
    BOOT_PROFILES,
    COMPID,
    DATA_STREAM_GROUPS,
    DEFAULT_RATES,
    EMU_CMD_CUT_LINK,
    FT_COMPID,
    HOMES,
    ID_STREAMS,
    STREAM_IDS,
    SYSID,
    Counters,
    EmuLink,
    Stream,
)
from sim.emulator_protocol import Protocol
from sim.emulator_telemetry import Telemetry
from sim.emulator_world import ToolLoad, World, load_world
from sim.faults import FaultInjector, FaultSpec, parse_fault_spec
from sim.ground import Ground
from sim.rigid_body import BodyState, RigidBody, RigidBodyParams
from sim.rotors import QuadRotors
from sim.scheduler import DEFAULT_CLIENT_DELAY, Scheduler
from sim.sensors import Estimator, ForceTorqueSensor, RealisticEstimator, SensorParams, load_real_world
from sim.wrenches import sum_wrenches, wrenches_from_tables

__all__ = ["BOOT_PROFILES", "DEFAULT_RATES", "Emulator", "EmulatorConfig", "World", "load_world", "main"]



# ------------------------------------------------------------------------------------------------ config
_MAX_CHUNK_S = 0.02  # s of simulated time advanced between two looks at the links
BOOT_HOLD_S = 30.0  # s of wall time --lockstep-at-boot holds simulated time for a client at most
_BOOT_POLL_S = 0.02  # s of wall time between two looks at a boot hold (a client's message ends it at once)


@dataclass
class EmulatorConfig:
    """Everything the command line sets (see :func:`build_parser` for the meaning of each)."""

    autopilot: str = "px4"
    px4_version: str = "1.15"
    api: str = "udpout://127.0.0.1:14540"
    gcs: str | None = "udpout://127.0.0.1:14550"
    truth: str | None = None
    vehicle: str = str(config_dir() / "vehicles" / "quad_x.toml")
    world: str | None = None
    speedup: float = 1.0
    seed: int = 0
    physics_hz: float = 1000.0
    rate_loop_hz: float = 500.0
    real_boot: bool = False
    boot: dict[str, float] = field(default_factory=dict)  # overrides of the boot stage times [s]
    rates: dict[str, dict[str, float]] = field(default_factory=dict)  # role -> msg -> Hz
    faults: dict[str, FaultSpec] = field(default_factory=dict)
    sensors: SensorParams = field(default_factory=SensorParams)
    ft_rate: float = 100.0
    truth_rate: float = 50.0
    params: dict[str, float] = field(default_factory=dict)
    duration: float | None = None  # simulated seconds, then exit
    tick_s: float = 0.004  # wall period of the scheduler in real-time mode
    lockstep: bool = False  # wait for the client's stamped setpoint after each API-link ATTITUDE (docs/lockstep.md)
    lockstep_timeout: float = 1.0  # wall time [s] one lockstep wait may last
    client_delay: float = DEFAULT_CLIENT_DELAY  # simulated compute time [s] of the client in lockstep
    lockstep_at_boot: bool = False  # engaged from the first ATTITUDE (a client answering from its first one)
    signing_key: str | None = None  # MAVLink 2 signing key file (offboard.link.signing); ArduPilot, PX4 main
    ideal: bool = False  # the clean world of before issue 12: exact estimate, no jitter, rate loop without dead time
    real_world: str | None = None  # realistic-world file (default config/realworld/<autopilot>.toml)
    legacy_sensors: bool = False  # --noise / --wander / --latency given: their estimate model instead

    def __post_init__(self) -> None:
        if self.autopilot not in ("px4", "ardupilot"):
            raise ValueError(f"--autopilot must be px4 or ardupilot, got {self.autopilot!r}")
        if self.px4_version not in ("1.13", "1.15", "main"):
            raise ValueError(f"--px4-version must be 1.13, 1.15 or main, got {self.px4_version!r}")
        if not (self.speedup > 0.0):
            raise ValueError(f"--speedup must be > 0 (or 'max'), got {self.speedup}")
        if not 200.0 <= self.physics_hz <= 20000.0:
            raise ValueError(f"--physics-hz must be in [200, 20000], got {self.physics_hz}")
        if not 100.0 <= self.rate_loop_hz <= self.physics_hz:
            raise ValueError(f"--rate-loop-hz must be in [100, physics-hz], got {self.rate_loop_hz}")
        if not (0.0 < self.ft_rate <= 1000.0 and 0.0 < self.truth_rate <= 1000.0):
            raise ValueError("--ft-rate and --truth-rate must be in (0, 1000] Hz")
        if not (math.isfinite(self.tick_s) and 0.0005 <= self.tick_s <= 0.05):
            raise ValueError(f"--tick must be in [0.0005, 0.05] s, got {self.tick_s}")
        if not (math.isfinite(self.lockstep_timeout) and 0.01 <= self.lockstep_timeout <= 60.0):
            raise ValueError(f"--lockstep-timeout must be in [0.01, 60] s, got {self.lockstep_timeout}")
        if not (math.isfinite(self.client_delay) and 0.0 <= self.client_delay <= 1.0):
            raise ValueError(f"--client-delay must be in [0, 1] s, got {self.client_delay}")
        if self.signing_key is not None and self.autopilot == "px4" and self.px4_version != "main":
            raise ValueError(f"--signing-key: PX4 {self.px4_version} has no MAVLink 2 signing (PX4 1.13 and 1.15 "
                             "do not sign; use --px4-version main or --autopilot ardupilot)")
        for role in ("api", "gcs", "truth"):
            url = getattr(self, role)
            if url is not None:
                try:
                    parse_url(url)
                except ValueError as exc:
                    raise ValueError(f"--{role}: {exc}") from None



# ------------------------------------------------------------------------------------------------ emulator
@dataclass
class Plant:
    """The simulated vehicle and what touches it: the rigid body, the rotors, the ground, the tool's ceiling
    contact, the scripted loads (at the CoG and at the tool tip) and their summed wrench."""

    body: RigidBody
    rotors: QuadRotors
    ground: Ground
    contact: ToolContact | None
    scripted: Any
    tool_load: ToolLoad | None
    wrench: Any

    @classmethod
    def build(cls, airframe: Airframe, world: World) -> Plant:
        """The plant of ``airframe`` in ``world``, at the world's start pose, at rest."""
        start = BodyState.from_euler(position=world.start_position, euler=(0.0, 0.0, world.start_yaw))
        body = RigidBody(RigidBodyParams.from_airframe(airframe), start)
        ground = Ground()
        contact = ToolContact(world.contact, world.ceiling) if world.ceiling is not None else None
        scripted = wrenches_from_tables(world.wrench_tables)
        tool_scripted = wrenches_from_tables(world.tool_wrench_tables)
        tool_load = ToolLoad(tool_scripted, world.contact.tool_offset) if tool_scripted is not None else None
        return cls(body, QuadRotors.from_airframe(airframe), ground, contact, scripted, tool_load,
                   sum_wrenches(ground, contact, scripted, tool_load))


class Emulator:
    """The emulator (see the module docstring). Create, ``await start()``, then ``await run()``.

    One object composed of parts made here, in one ``__init__``: the :class:`Plant` (``plant``; ``body``,
    ``rotors``, ``ground``, ``contact``, ``tool_load`` and ``wrench`` name its parts), the autopilot personality
    (``ap``), the sensors (``estimator``, ``ft``), the links (``links``, ``truth_link``; opened by :meth:`start`),
    the inbound :class:`~sim.emulator_protocol.Protocol` (``protocol``), the outbound
    :class:`~sim.emulator_telemetry.Telemetry` (``telemetry``), the :class:`~sim.emulator_world.World` (``world``)
    and the :class:`~sim.scheduler.Scheduler` (``scheduler``) that paces real time, speedup and lockstep.

    Parameters
    ----------
    cfg : EmulatorConfig
    airframe : Airframe, optional
        Overrides ``cfg.vehicle``.
    world : World, optional
        Overrides ``cfg.world``.
    """

    def __init__(self, cfg: EmulatorConfig, airframe: Airframe | None = None, world: World | None = None) -> None:
        self.cfg = cfg
        self.airframe = airframe or load_airframe(cfg.vehicle)
        self.world = world if world is not None else load_world(cfg.world)
        self.dt = 1.0 / cfg.physics_hz
        self.n_ctrl = max(1, round(cfg.physics_hz / cfg.rate_loop_hz))
        boot = BOOT_PROFILES[(cfg.autopilot, cfg.real_boot)]
        if cfg.boot:
            unknown = set(cfg.boot) - set(boot.__dict__)
            if unknown:
                raise ValueError(f"--boot: unknown stage(s) {sorted(unknown)}; stages: {sorted(boot.__dict__)}")
            boot = BootProfile(**{**boot.__dict__, **cfg.boot})
        rw_file = None if cfg.ideal else load_real_world(
            cfg.real_world or config_dir() / "realworld" / f"{cfg.autopilot}.toml")
        rate_loop = rw_file.rate_loop() if rw_file is not None else None
        if cfg.autopilot == "px4":
            self.ap: Autopilot = PX4(self.airframe, boot, self.dt, self.n_ctrl, version=cfg.px4_version,
                                     rate_loop=rate_loop)
        else:
            self.ap = ArduCopter(self.airframe, boot, self.dt, self.n_ctrl, rate_loop=rate_loop)
        for name, value in cfg.params.items():
            why = self.ap.params.set(name, value)
            if why:
                raise ValueError(f"--param {name}={value}: {why}")
        self.home = HOMES[cfg.autopilot]
        self.plant = Plant.build(self.airframe, self.world)
        start = self.plant.body.state
        self.real_world = rw_file
        rw = rw_file
        if rw is not None and not cfg.legacy_sensors:
            self.estimator: Estimator | RealisticEstimator = RealisticEstimator(rw, random.Random(cfg.seed + 1))
        else:
            self.estimator = Estimator(cfg.sensors, random.Random(cfg.seed + 1))
        self.ft = ForceTorqueSensor(cfg.sensors.ft_noise, random.Random(cfg.seed + 2))
        self.t = 0.0
        self.k = 0
        self.est = Estimate(start.position, start.velocity, start.quaternion, start.rates)
        self.est_reported = self.est  # what MAVLink reports (the realistic world's latency behind ``est``)
        self._v_prev = start.velocity
        self.accel_world = (0.0, 0.0, 0.0)
        self.commands = [0.0, 0.0, 0.0, 0.0]
        self.counters = Counters()
        self.links: list[EmuLink] = []
        self.truth_link: EmuLink | None = None
        self._queue: list[tuple[float, int, Callable[[], None]]] = []
        self._qseq = 0
        self._next_event = 0.0
        self._text_last: dict[str, float] = {}
        self._loop: asyncio.AbstractEventLoop | None = None
        self._done: asyncio.Future | None = None
        self._handle: asyncio.Handle | None = None
        self._in_tick = False
        self._boot_hold = cfg.lockstep_at_boot  # simulated time waits for the client (see _boot_holds)
        self._hold_to_first_wait = cfg.lockstep_at_boot  # the client's messages act at the first wait (client_heard)
        self._client_heard = False
        self._held_links: list[EmuLink] = []
        self.scheduler = Scheduler(cfg.speedup, cfg.tick_s, cfg.lockstep, cfg.lockstep_timeout, cfg.client_delay,
                                   engaged=cfg.lockstep_at_boot)
        self.protocol = Protocol(self)
        self.telemetry = Telemetry(self)
        self.wall_start = 0.0
        self.cpu_start = 0.0
        self.signing_key = load_key(cfg.signing_key) if cfg.signing_key else None  # SigningError: a ValueError

    # ------------------------------------------------------------------ the parts, by their usual names
    @property
    def body(self) -> RigidBody:
        return self.plant.body

    @property
    def rotors(self) -> QuadRotors:
        return self.plant.rotors

    @property
    def ground(self) -> Ground:
        return self.plant.ground

    @property
    def contact(self) -> ToolContact | None:
        return self.plant.contact

    @property
    def tool_load(self) -> ToolLoad | None:
        return self.plant.tool_load

    @property
    def wrench(self) -> Any:
        return self.plant.wrench

    STATS_ORDER: ClassVar[tuple[str, ...]] = Telemetry.STATS_ORDER

    @property
    def max_stream_hz(self) -> float:
        """Fastest a stream can run [Hz]: once per control loop."""
        return self.protocol.max_stream_hz

    def build(self, m: Any, name: str) -> Any | None:
        """The message ``name`` now (:meth:`sim.emulator_telemetry.Telemetry.build`)."""
        return self.telemetry.build(m, name)

    def truth(self) -> dict[str, Any]:
        """The true state and the autopilot's status now (in-process API)."""
        return self.telemetry.truth()

    def stats(self) -> dict[str, float]:
        """All counters (:meth:`sim.emulator_telemetry.Telemetry.stats`)."""
        return self.telemetry.stats()

    def stats_vector(self) -> list[float]:
        """The counters in :attr:`STATS_ORDER` (the EMUSTATS array)."""
        return self.telemetry.stats_vector()

    def _on_message(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        self.protocol._on_message(link, msg, peer)

    def _h_request_data_stream(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        self.protocol._h_request_data_stream(link, msg, peer)

    def _set_interval(self, link: EmuLink, mid: int, interval_us: float) -> tuple[int, str | None]:
        return self.protocol._set_interval(link, mid, interval_us)

    # ------------------------------------------------------------------ setup
    async def start(self) -> dict[str, Any]:
        """Open the links; returns the ready information (also printed by :func:`main`)."""
        cfg = self.cfg
        roles = [("api", cfg.api), ("gcs", cfg.gcs)]
        info: dict[str, Any] = {"autopilot": cfg.autopilot}
        if cfg.autopilot == "px4":
            info["px4_version"] = cfg.px4_version
        if self.signing_key is not None:
            info["signing"] = self.signing_key.fingerprint
        for index, (role, url) in enumerate(roles):
            if url is None:
                continue
            link = EmuLink(role, index, parse_url(url))
            await self._open(link)
            link.sensor_codec = MavlinkCodec(SYSID, FT_COMPID)
            if self.signing_key is not None:  # signed telemetry; unsigned input dropped but the autopilot's allow-list
                link.conn.codec.enable_signing(self.signing_key, SigningClock(None),  # type: ignore[union-attr]
                                               UNSIGNED_ALLOWED[cfg.autopilot], link_id=link.index)
                link.sensor_codec.enable_signing(self.signing_key, SigningClock(None), link_id=link.index)
                if role == "api":
                    link.conn.on_refused = lambda peer, lk=link: self.client_refused(lk)  # type: ignore[union-attr]
            self.links.append(link)
            info[role] = str(link.url)
            info[f"{role}_local_port"] = link.conn.link.local_port  # type: ignore[union-attr]
        if cfg.truth:
            tl = EmuLink("truth", 99, parse_url(cfg.truth))
            await self._open(tl)
            tl.set_rate("TRUTH", cfg.truth_rate, 0.0)
            tl.set_rate("EMUSTATS", 2.0, 0.0)
            self.truth_link = tl
            info["truth"] = str(tl.url)
            info["truth_local_port"] = tl.conn.link.local_port  # type: ignore[union-attr]
        info.update(speedup=cfg.speedup if math.isfinite(cfg.speedup) else "max", physics_hz=cfg.physics_hz,
                    rate_loop_hz=cfg.physics_hz / self.n_ctrl, seed=cfg.seed, lockstep=cfg.lockstep)
        if cfg.lockstep:
            info.update(lockstep_timeout=cfg.lockstep_timeout, client_delay=cfg.client_delay,
                        lockstep_at_boot=cfg.lockstep_at_boot)
        self._recompute_next()
        return info

    async def _open(self, link: EmuLink) -> None:
        conn = await open_mavlink(link.url, SYSID, COMPID, lambda m, p, lk=link: self._on_message(lk, m, p))
        link.conn = conn
        cfg = self.cfg
        if link.role in ("api", "gcs"):
            rates = dict(DEFAULT_RATES[(cfg.autopilot, link.role)])
            rates.update(cfg.rates.get(link.role, {}))
            rates.pop("FT_SENSOR", None)
            if link.role == "api":  # the tool's sensor streams on the API link with either personality
                rates["FT_SENSOR"] = cfg.rates.get("api", {}).get("FT_SENSOR", cfg.ft_rate)
            for name, hz in rates.items():
                link.set_rate(name, hz, 0.0)
            spec = cfg.faults.get(link.role) or self.world.faults.get(link.role) or FaultSpec()
            link.fault_out = FaultInjector(spec, random.Random(self.cfg.seed * 7919 + 17 + link.index))
            link.fault_in = FaultInjector(spec, random.Random(self.cfg.seed * 7919 + 101 + link.index))

    # ------------------------------------------------------------------ running
    async def run(self) -> None:
        """Run until :meth:`stop` (or ``cfg.duration`` simulated seconds)."""
        self._loop = asyncio.get_running_loop()
        self._done = self._loop.create_future()
        self.scheduler.start(self.t, self._loop.time())
        self.wall_start = time.perf_counter()
        self.cpu_start = time.process_time()
        self._handle = self._loop.call_soon(self._tick)
        try:
            await self._done
        finally:
            if self._handle is not None:
                self._handle.cancel()

    def stop(self) -> None:
        if self._done is not None and not self._done.done():
            self._done.set_result(None)

    def close(self) -> None:
        for link in [*self.links, *([self.truth_link] if self.truth_link else [])]:
            if link.conn is not None:
                link.conn.close()

    def _tick(self) -> None:
        loop = self._loop
        assert loop is not None
        if self._done is None or self._done.done():
            return
        self._in_tick = True
        try:
            self._advance(loop)
        finally:
            self._in_tick = False

    def _advance(self, loop: asyncio.AbstractEventLoop) -> None:
        """One wake-up: read the links, ask the scheduler how far to go, step, and plan the next wake-up."""
        self._drain_links()
        sched = self.scheduler
        now_w = loop.time()
        if self._boot_hold and self._boot_holds(now_w):
            self._handle = loop.call_at(now_w + _BOOT_POLL_S, self._tick)
            return
        if sched.blocked and sched.check_timeout(self.t, now_w):
            self._hold_to_first_wait = False
            self._release_input()
        if not sched.engaged:
            self._release_input()
        # --lockstep-at-boot, from the client's first message to the first wait (PX4: its telemetry starts 0.2 s
        # after boot): as fast as possible, so the client's first commands meet their answers before any timeout
        # of its own that counts local time (there is no vehicle clock before the first stamped message)
        target = self.t + _MAX_CHUNK_S if self._hold_to_first_wait else sched.target(self.t, now_w, _MAX_CHUNK_S)
        # Advance at most one chunk of simulated time before letting the loop read the links again: a catch-up
        # after a stall must not run past a setpoint or command that is already waiting in a socket.
        end = min(target, self.t + _MAX_CHUNK_S)
        try:
            while not sched.blocked and self.t + 0.5 * self.dt <= end:
                self.step()
                if self.cfg.duration is not None and self.t >= self.cfg.duration:
                    self.stop()
                    return
        except Exception as exc:  # never die silently inside a callback
            print(f"emulator: internal error at t = {self.t:.3f} s: {exc!r}", file=sys.stderr)
            if self._done is not None and not self._done.done():
                self._done.set_exception(exc)
            return
        if sched.blocked:  # lockstep: wait for the stamped setpoint (it wakes us) or the timeout
            sched.begin_wait(loop.time())
            self._hold_to_first_wait = False
            self._release_input()  # what came after the last answer acts now, at this wait's simulated time
        if sched.blocked:
            self._handle = loop.call_at(sched.deadline, self._tick)
        elif sched.unpaced or self._hold_to_first_wait or self.t + 0.5 * self.dt <= target:
            self._handle = loop.call_soon(self._tick)  # more to do: after the pending I/O
        else:
            self._handle = loop.call_at(now_w + self.cfg.tick_s, self._tick)

    def _boot_holds(self, now_w: float) -> bool:
        """``--lockstep-at-boot``: True while simulated time waits for the client, so that a client answering every
        ATTITUDE (the app's ``--lockstep``) meets the same vehicle at the same simulated time in every run.

        Simulated time holds until the client's first message on the API link (a ``udpout`` API link first steps one
        chunk, so its first HEARTBEAT tells a listening client where to speak); then, where the autopilot streams
        no ATTITUDE until asked (ArduPilot), after the first step (its first HEARTBEAT) until the client asks for
        ATTITUDE. At most :data:`BOOT_HOLD_S` of wall time (counted ``lockstep_boot_timeouts``, then free-run)."""
        api = next((lk for lk in self.links if lk.role == "api"), None)
        if api is None or (self._client_heard and "ATTITUDE" in api.streams):
            released = True
        elif now_w - self.scheduler.t0_wall > BOOT_HOLD_S:
            self.scheduler.stats.lockstep_boot_timeouts += 1
            print(f"emulator: --lockstep-at-boot: no client on the API link streaming ATTITUDE within "
                  f"{BOOT_HOLD_S:g} s of wall time; free-running", file=sys.stderr)
            self._hold_to_first_wait = False
            self._release_input()
            released = True
        else:
            released = False
        if released:
            self._boot_hold = False
            self.scheduler.start(self.t, now_w)  # the pacing starts with the client
            return False
        if self.k == 0 and (self._client_heard or (api is not None and api.url.scheme == "udpout")):
            return False  # one chunk, for the first HEARTBEAT (udpout: to the fixed address, so the client can speak)
        # simulated time stands still: what the client asks is handled at once, one message at a time (the API link
        # holds again after each, client_heard), and no further once ATTITUDE is asked for: what comes after that
        # acts at the first wait. Else whether the client's next request (sent on the answer to the ATTITUDE one)
        # was still handled here or at the first wait would depend on when its datagram came (ArduPilot's stream
        # requests: two lockstep flights differed from t = 0.203 s on)
        while self._held_links and not (self._client_heard and "ATTITUDE" in api.streams):
            link = self._held_links.pop(0)
            if link.conn is not None:
                link.conn.release()
        return True

    @property
    def boot_holding(self) -> bool:
        """True while ``--lockstep-at-boot`` holds simulated time for the API client (see :meth:`_boot_holds`)."""
        return self._boot_hold

    def client_heard(self, link: EmuLink) -> None:
        """A message from a client on the API link: it ends a boot hold at once. With ``--lockstep-at-boot`` what
        the client sends next, until the first lockstep wait, acts at that wait (or, while simulated time stands
        still for an ATTITUDE stream to be asked for, at the next wake-up): not at whatever simulated time the
        emulator happened to reach meanwhile (PX4's telemetry starts 0.2 s after boot)."""
        self._client_heard = True
        if self._hold_to_first_wait:
            self.hold_input(link)
        if self._boot_hold:
            self.wake()

    def client_refused(self, link: EmuLink) -> None:
        """Frames from a client on the API link that signing refused: a boot hold ends (free-running, as a real
        autopilot streams to whoever it cannot trust), since that client's answers would never count."""
        if self._boot_hold:
            print("emulator: --lockstep-at-boot: the API client's frames fail signing; free-running",
                  file=sys.stderr)
            self._boot_hold = False
            self._hold_to_first_wait = False
            self._release_input()
            self.scheduler.start(self.t, self.wall_time())
            self.wake()

    def hold_input(self, link: EmuLink) -> None:
        """Keep what ``link`` receives from now on until the next lockstep wait (:meth:`_release_input`)."""
        if link.conn is not None and link not in self._held_links:
            link.conn.hold()
            self._held_links.append(link)

    def _release_input(self) -> None:
        """Hand over, at the current simulated time, what the held links received since the client's answer."""
        while self._held_links:
            link = self._held_links.pop(0)
            if link.conn is not None:
                link.conn.release()

    def wall_time(self) -> float:
        """Wall (event-loop) time [s]; read only for pacing and the lockstep timeout."""
        return self._loop.time() if self._loop is not None else time.monotonic()

    def wake(self) -> None:
        """A lockstep wait (or a boot hold) ended outside :meth:`_tick` (a datagram callback): step again at once."""
        if self._in_tick or self._loop is None or self._done is None or self._done.done():
            return
        if self._handle is not None:
            self._handle.cancel()
        self._handle = self._loop.call_soon(self._tick)

    def _drain_links(self) -> None:
        """Hand every datagram already waiting on a link to its protocol before stepping (oldest first).

        asyncio's datagram transport reads one datagram per event-loop iteration. While the emulator catches up
        after a stall it runs chunk after chunk, one iteration each, and the client's setpoints queue up in the
        socket: it then applies ever older ones (measured under load: 180 ms of simulated time with the setpoint
        from before a disturbance). A real autopilot handles every message waiting at each cycle.
        """
        for link in self._all_links():
            if link.conn is not None:
                link.conn.drain()

    def step(self) -> None:
        """One physics step (and the control loops every ``n_ctrl`` steps, and due events)."""
        self.k += 1
        body = self.body
        if self.k % self.n_ctrl == 0:
            s = body.flat
            pos, vel, q, w = (s[0], s[1], s[2]), (s[3], s[4], s[5]), (s[6], s[7], s[8], s[9]), (s[10], s[11], s[12])
            h = self.dt * self.n_ctrl
            vp = self._v_prev
            self.accel_world = ((vel[0] - vp[0]) / h, (vel[1] - vp[1]) / h, (vel[2] - vp[2]) / h)
            self._v_prev = vel
            self.est = self.estimator.update(self.t, pos, vel, q, w)
            self.est_reported = self.estimator.reported or self.est
            cmds = self.ap.control(self.t, self.est, self.ground.in_contact(pos))
            if not all(math.isfinite(u) for u in cmds):  # last guard before the motors: zero thrust, counted
                self.counters.nonfinite_motor_commands += 1
                cmds = [0.0] * len(cmds)
            self.commands = cmds
        self.rotors.step(self.dt, self.commands)
        rho, tau = self.rotors.wrench()
        body.step(self.dt, rho, tau, self.wrench)
        self.t = body.time
        if self.t >= self._next_event or self.ap.texts:
            self._events()

    def _events(self) -> None:
        t = self.t
        q = self._queue
        while q and q[0][0] <= t:
            _, _, fn = heapq.heappop(q)
            fn()
        for link in self._all_links():
            for name, st in list(link.streams.items()):
                if st.next_t <= t:
                    st.next_t += self.telemetry.interval(name, st.interval)
                    # A slot already past by less than the telemetry jitter (a stream faster than its jitter:
                    # ATTITUDE at 1 kHz, 2 ms) goes out at the next step, after this one: messages bunch, as a
                    # real autopilot's queue does, instead of vanishing (29 % were dropped: 708 of 1000 Hz).
                    # Further behind (the stream was just asked for, or simulated time jumped): from now on.
                    if st.next_t <= t - st.interval - self.telemetry.jitter:
                        st.next_t = t + st.interval
                    self.telemetry._emit(link, name)
        self._drain_texts()
        self._recompute_next()

    def _recompute_next(self) -> None:
        nxt = self._queue[0][0] if self._queue else math.inf
        for link in self._all_links():
            for st in link.streams.values():
                if st.next_t < nxt:
                    nxt = st.next_t
        if self.ap.texts:
            nxt = self.t
        self._next_event = nxt

    def _all_links(self) -> list[EmuLink]:
        return [*self.links, self.truth_link] if self.truth_link is not None else self.links

    def schedule(self, t: float, fn: Callable[[], None]) -> None:
        """Run ``fn`` at simulated time ``t`` [s] (fault delays)."""
        self._qseq += 1
        heapq.heappush(self._queue, (t, self._qseq, fn))
        if t < self._next_event:
            self._next_event = t

    # ------------------------------------------------------------------ sending
    def _send(self, link: EmuLink, msg: Any, peer: Peer | None = None) -> None:
        conn = link.conn
        if conn is None:
            return
        frame = conn.codec.encode(msg)
        self._send_frame(link, frame, peer)

    def _send_frame(self, link: EmuLink, frame: bytes, peer: Peer | None = None,
                    on_sent: Callable[[], None] | None = None) -> None:
        """Send ``frame`` through the link's outgoing faults; ``on_sent()`` when a copy reaches the socket."""
        conn = link.conn
        if conn is None:
            return
        fi = link.fault_out
        if fi is None or (not fi.spec.active and not fi.extra_cuts):
            conn.send_frame(frame, peer)
            if on_sent is not None:
                on_sent()
            return
        for rt in fi.process(self.t):
            if rt <= self.t:
                conn.send_frame(frame, peer)
                if on_sent is not None:
                    on_sent()
            else:
                self.schedule(rt, lambda c=conn, f=frame, p=peer, cb=on_sent: (c.send_frame(f, p), cb and cb()))

    def text(self, severity: int, text: str, link: EmuLink | None = None, key: str | None = None) -> None:
        """STATUSTEXT on ``link`` (or the vehicle links), rate-limited to 1/s per ``key``."""
        k = key or text
        last = self._text_last.get(k)
        if last is not None and self.t - last < 1.0:
            return
        self._text_last[k] = self.t
        self.counters.statustexts += 1
        targets = [link] if link is not None else self.links
        for lk in targets:
            self._send(lk, lk.conn.mav.statustext_encode(severity, text[:50].encode()))  # type: ignore[union-attr]

    def _drain_texts(self) -> None:
        while self.ap.texts:
            sev, txt = self.ap.texts.popleft()
            self.text(sev, txt, key=f"ap:{txt}")


# ------------------------------------------------------------------------------------------------ CLI
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m sim",
        description="MAVLink 2 emulator of a PX4 or ArduPilot quadrotor (no SITL, no hardware).",
        epilog="Prints one line 'EMULATOR READY {json}' once serving. Stop with Ctrl-C / SIGTERM.",
    )
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    p.add_argument("--px4-version", choices=("1.13", "1.15", "main"), default="1.15",
                   help="reported in AUTOPILOT_VERSION; 1.13 obeys SET_ACTUATOR_CONTROL_TARGET, 1.15 drops it; main "
                   "drops it and reports 0.0.0 (PX4 built from a tree without git tags)")
    p.add_argument("--api", default="udpout://127.0.0.1:14540", help="API (companion) link URL")
    p.add_argument("--gcs", default="udpout://127.0.0.1:14550", help="GCS link URL, or 'none'")
    p.add_argument("--truth", default=None,
                   help="truth link URL for tests (e.g. tcpin://127.0.0.1:0: lossless for a slow reader)")
    p.add_argument("--vehicle", default=str(config_dir() / "vehicles" / "quad_x.toml"), help="vehicle file (TOML)")
    p.add_argument("--world", default=None, help="scenario/world file (TOML): ceiling, tool, wrenches, faults")
    p.add_argument("--speedup", default="1", help="simulated time / wall time, or 'max'")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--physics-hz", type=float, default=1000.0)
    p.add_argument("--rate-loop-hz", type=float, default=500.0, help="autopilot loops (>= 400 recommended)")
    p.add_argument("--real-boot", action="store_true", help="the boot delays measured on SITL (slow)")
    p.add_argument("--boot", default="", metavar="STAGE=S,...",
                   help="override boot stage times [s]: telemetry, position, armable, mode_ignore, spool, "
                   "local_position")
    p.add_argument("--rate", action="append", default=[], metavar="ROLE:MSG=HZ",
                   help="stream rate override, e.g. api:ATTITUDE=250 (0 disables)")
    p.add_argument("--fault", action="append", default=[], metavar="ROLE:SPEC",
                   help="link faults, e.g. api:loss=0.1,latency=0.05,cut=10-12 (see sim.faults)")
    p.add_argument("--ideal", action="store_true",
                   help="the clean world: exact estimate, no telemetry jitter, rate loop without dead time (default: "
                   "the realistic world of config/realworld/<autopilot>.toml, docs/realworld.md)")
    p.add_argument("--real-world", default=None, metavar="FILE",
                   help="realistic-world file (estimate error, telemetry jitter, rate loop); ignored with --ideal")
    p.add_argument("--noise", action="store_true", help="typical sensor noise on the reported state")
    p.add_argument("--wander", type=float, default=0.0, help="position estimate wander std [m] (PX4 SIH: ~0.7)")
    p.add_argument("--latency", type=float, default=0.0, help="estimate latency [s]")
    p.add_argument("--ft-rate", type=float, default=100.0, help="FT_SENSOR rate on the API link [Hz]")
    p.add_argument("--truth-rate", type=float, default=50.0, help="TRUTH rate on the truth link [Hz]")
    p.add_argument("--tick", type=float, default=0.004,
                   help="wall period [s] of the real-time scheduler (default 0.004): the links are read between two "
                   "ticks, so a setpoint waits up to tick x speedup of simulated time")
    p.add_argument("--lockstep", action="store_true",
                   help="while the client streams setpoints stamped with the ATTITUDE's time, simulated time waits for "
                   "each one (see docs/lockstep.md); free-runs at --speedup before, after and on a timeout")
    p.add_argument("--lockstep-timeout", type=float, default=1.0,
                   help="wall time [s] one lockstep wait may last before it free-runs (counted; default 1.0)")
    p.add_argument("--client-delay", type=float, default=DEFAULT_CLIENT_DELAY,
                   help="simulated compute time [s] of the client between an ATTITUDE and its setpoint in lockstep "
                   f"(default {DEFAULT_CLIENT_DELAY}: the app's measured loop latency p50 at 250 Hz)")
    p.add_argument("--lockstep-at-boot", action="store_true",
                   help="lockstep engaged from the first ATTITUDE (for a client that answers every ATTITUDE from the "
                   "first one: the whole run is then bit for bit)")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="initial parameter value")
    p.add_argument("--signing-key", default=None, metavar="FILE",
                   help="MAVLink 2 signing key file (mode 0600; 32 bytes, 64 hex characters or an ASCII passphrase): "
                   "telemetry signed, unsigned / badly signed / replayed input dropped and counted, but the "
                   "autopilot's unsigned allow-list (ArduPilot; PX4 main only: 1.13 and 1.15 have no signing)")
    p.add_argument("--duration", type=float, default=None, help="exit after this many simulated seconds")
    return p


def config_from_args(argv: list[str]) -> EmulatorConfig:
    """Parse the command line into an :class:`EmulatorConfig` (ValueError with a clear message)."""
    a = build_parser().parse_args(argv)
    rates: dict[str, dict[str, float]] = {}
    for item in a.rate:
        try:
            role, rest = item.split(":", 1)
            name, hz = rest.split("=", 1)
            rates.setdefault(role, {})[name.strip().upper()] = float(hz)
        except ValueError:
            raise ValueError(f"--rate {item!r}: expected ROLE:MSG=HZ, e.g. api:ATTITUDE=250") from None
        if role not in ("api", "gcs") or name.strip().upper() not in STREAM_IDS:
            raise ValueError(f"--rate {item!r}: role api|gcs, message one of {sorted(STREAM_IDS)}")
    faults: dict[str, FaultSpec] = {}
    for item in a.fault:
        role, _, spec = item.partition(":")
        if role not in ("api", "gcs") or not spec:
            raise ValueError(f"--fault {item!r}: expected ROLE:SPEC with ROLE api or gcs")
        faults[role] = parse_fault_spec(spec)
    params: dict[str, float] = {}
    for item in a.param:
        name, _, v = item.partition("=")
        try:
            params[name.strip()] = float(v)
        except ValueError:
            raise ValueError(f"--param {item!r}: expected NAME=NUMBER") from None
    boot: dict[str, float] = {}
    for item in filter(None, (x.strip() for x in a.boot.split(","))):
        k, _, v = item.partition("=")
        try:
            boot[k.strip()] = float(v)
        except ValueError:
            raise ValueError(f"--boot {item!r}: expected STAGE=SECONDS") from None
    speed = math.inf if a.speedup == "max" else float(a.speedup)
    sensors = SensorParams.noisy() if a.noise else SensorParams()
    sensors = SensorParams(**{**sensors.__dict__, "wander": a.wander, "latency": a.latency})
    legacy = bool(a.noise or a.wander or a.latency)
    return EmulatorConfig(
        autopilot=a.autopilot, px4_version=a.px4_version, api=a.api,
        gcs=None if a.gcs.lower() == "none" else a.gcs, truth=a.truth, vehicle=a.vehicle, world=a.world,
        speedup=speed, seed=a.seed, physics_hz=a.physics_hz, rate_loop_hz=a.rate_loop_hz, real_boot=a.real_boot,
        boot=boot,
        rates=rates, faults=faults, sensors=sensors, ft_rate=a.ft_rate, truth_rate=a.truth_rate, params=params,
        duration=a.duration, tick_s=a.tick, lockstep=a.lockstep or a.lockstep_at_boot,
        lockstep_timeout=a.lockstep_timeout, client_delay=a.client_delay, lockstep_at_boot=a.lockstep_at_boot,
        signing_key=a.signing_key,
        ideal=a.ideal, real_world=a.real_world, legacy_sensors=legacy,
    )


async def _serve(emu: Emulator) -> int:
    try:
        info = await emu.start()
    except OSError as exc:
        print(f"emulator: {exc}", file=sys.stderr)
        emu.close()
        return 2
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError, RuntimeError):
            loop.add_signal_handler(sig, emu.stop)
    print("EMULATOR READY " + json.dumps(info), flush=True)
    try:
        await emu.run()
    finally:
        emu.close()
        wall = time.perf_counter() - emu.wall_start
        cpu = time.process_time() - emu.cpu_start
        print("emulator: stats " + json.dumps({"t": round(emu.t, 3), "wall_s": round(wall, 4), "cpu_s": round(cpu, 4),
                                               **emu.stats()}), file=sys.stderr, flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``python -m sim`` and ``offboard emulate``; returns the exit code."""
    try:
        cfg = config_from_args(list(sys.argv[1:] if argv is None else argv))
        emu = Emulator(cfg)  # validates the vehicle and world files and the parameters; opens no socket
    except (ValueError, ParameterError) as exc:
        print(f"emulator: {exc}", file=sys.stderr)
        return 2
    try:
        return asyncio.run(_serve(emu))
    except KeyboardInterrupt:
        return 0
