"""MAVLink 2 plant emulator: an emulated PX4 or ArduPilot flying the simulated quadrotor, on real sockets.

Run ``python -m sim --help`` (or ``offboard emulate --help``). Once serving it prints exactly one line::

    EMULATOR READY {"autopilot": "px4", "api": "udpout://127.0.0.1:14540", "api_local_port": 40123, ...}

naming every link's URL and bound local port, and flushes stdout: tests wait for it instead of sleeping.

Links (each a MAVSDK-style URL, :mod:`offboard.link.urls`):

* ``--api`` (default ``udpout://127.0.0.1:14540``, like PX4 SITL's onboard link) and ``--gcs`` (default
  ``udpout://127.0.0.1:14550``; ``none`` disables it). Both carry the vehicle (sysid 1, compid 1), several
  clients at once, and forward MAVLink between each other (a ground station on one reaches the app on the other).
* ``--truth URL`` (optional, e.g. ``udpin://127.0.0.1:0``): the ground truth for tests and run summaries, never
  forwarded. It streams DEBUG_FLOAT_ARRAY ``name="TRUTH"``, ``array_id=2`` at ``--truth-rate`` (default 50 Hz),
  ``time_usec`` = simulated time, data = [x, y, z (m, NED), vx, vy, vz (m/s, NED), qw, qx, qy, qz (body→world),
  p, q, r (rad/s, FRD), armed, landed, custom_mode, last_setpoint_time (s, NaN if none), failsafe_time (s, NaN
  if none), contact force on the tool tip fx, fy, fz (N, body FRD), sim time (s)] and ``name="EMUSTATS"``,
  ``array_id=3`` at 2 Hz with the counters of :meth:`Emulator.stats_vector`. A COMMAND_LONG MAV_CMD_USER_1
  (31010) on the truth link with param1 = link index (0 api, 1 gcs) and param2 = seconds cuts that link from now
  on (both ways) - a scheduled-at-run-time link loss. In-process users call :meth:`Emulator.truth`.

Clock: the physics runs at ``--physics-hz`` (default 1000) and the autopilot loops every ``n_ctrl`` steps
(``--rate-loop-hz``, default 500); simulated time runs ``--speedup`` times faster than wall time (``max``: as
fast as the CPU allows). Every timestamp on the wire (time_boot_ms, time_usec, TIMESYNC) is simulated time.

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
import os
import random
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar

from offboard.airframe import Airframe, load_airframe
from offboard.link.mavlink import MavlinkConnection, attitude_target_thrust_body, dialect, open_mavlink
from offboard.link.transport import Peer
from offboard.link.urls import LinkUrl, parse_url
from offboard.physics.params import ParameterError
from offboard.physics.rotations import euler_from_quat
from sim.autopilot.ardupilot import ArduCopter
from sim.autopilot.core import Autopilot, BootProfile, Estimate, Result, Severity
from sim.autopilot.params import from_wire, to_wire
from sim.autopilot.px4 import PX4
from sim.contact import ToolContact
from sim.emulator_world import World, load_world
from sim.faults import FaultInjector, FaultSpec, parse_fault_spec
from sim.ground import Ground
from sim.rigid_body import BodyState, RigidBody, RigidBodyParams
from sim.rotors import QuadRotors
from sim.sensors import Estimator, ForceTorqueSensor, SensorParams
from sim.wrenches import sum_wrenches, wrenches_from_tables

__all__ = ["BOOT_PROFILES", "DEFAULT_RATES", "Emulator", "EmulatorConfig", "World", "load_world", "main"]

mav = dialect("common")
SYSID, COMPID = 1, 1
EMU_CMD_CUT_LINK = 31010  # MAV_CMD_USER_1 on the truth link

BOOT_PROFILES: dict[tuple[str, bool], BootProfile] = {
    ("px4", False): BootProfile(telemetry=0.2, position=0.3, armable=0.5),
    ("px4", True): BootProfile(telemetry=1.0, position=1.0, armable=5.0),
    ("ardupilot", False): BootProfile(telemetry=0.2, position=0.6, armable=1.0, mode_ignore=0.5, spool=0.5),
    ("ardupilot", True): BootProfile(telemetry=1.0, position=18.0, armable=22.0, mode_ignore=1.0, spool=2.5,
                                     local_position=37.0),
}

# Default stream rates [Hz] per link role: PX4 SITL's "onboard" set on the API link, lower ones for the GCS.
DEFAULT_RATES: dict[tuple[str, str], dict[str, float]] = {
    ("px4", "api"): {
        "HEARTBEAT": 1.0, "ATTITUDE": 100.0, "HIGHRES_IMU": 50.0, "ATTITUDE_QUATERNION": 50.0,
        "LOCAL_POSITION_NED": 30.0, "ODOMETRY": 30.0, "TIMESYNC": 10.0, "SYS_STATUS": 5.0,
        "EXTENDED_SYS_STATE": 5.0, "GLOBAL_POSITION_INT": 10.0, "SERVO_OUTPUT_RAW": 10.0,
        "ACTUATOR_OUTPUT_STATUS": 10.0, "HOME_POSITION": 0.5, "FT_SENSOR": 100.0,
    },
    ("px4", "gcs"): {
        "HEARTBEAT": 1.0, "ATTITUDE": 20.0, "ATTITUDE_QUATERNION": 10.0, "LOCAL_POSITION_NED": 5.0,
        "GLOBAL_POSITION_INT": 5.0, "SYS_STATUS": 1.0, "EXTENDED_SYS_STATE": 1.0, "SERVO_OUTPUT_RAW": 1.0,
        "HOME_POSITION": 0.5,
    },
    ("ardupilot", "api"): {"HEARTBEAT": 1.0},
    ("ardupilot", "gcs"): {"HEARTBEAT": 1.0},
}
# REQUEST_DATA_STREAM groups (ArduPilot) -> messages
DATA_STREAM_GROUPS: dict[int, tuple[str, ...]] = {
    1: ("HIGHRES_IMU",),
    2: ("SYS_STATUS", "EXTENDED_SYS_STATE"),
    3: ("SERVO_OUTPUT_RAW",),
    6: ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"),
    10: ("ATTITUDE",),
    11: (),
    12: (),
}
STREAM_IDS: dict[str, int] = {
    "HEARTBEAT": 0, "SYS_STATUS": 1, "ATTITUDE": 30, "ATTITUDE_QUATERNION": 31, "LOCAL_POSITION_NED": 32,
    "GLOBAL_POSITION_INT": 33, "SERVO_OUTPUT_RAW": 36, "HIGHRES_IMU": 105, "TIMESYNC": 111,
    "EXTENDED_SYS_STATE": 245, "HOME_POSITION": 242, "ODOMETRY": 331, "ACTUATOR_OUTPUT_STATUS": 375,
    "FT_SENSOR": 350,
}
ID_STREAMS = {v: k for k, v in STREAM_IDS.items()}
HOMES = {"px4": (47.397742, 8.545594, 488.0), "ardupilot": (-35.363262, 149.165237, 584.0)}
_NEEDS_POSITION = {"LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "ODOMETRY", "HOME_POSITION"}
_NAN = float("nan")
_DEBUG = bool(os.environ.get("EMULATOR_DEBUG"))


# ------------------------------------------------------------------------------------------------ config
@dataclass
class EmulatorConfig:
    """Everything the command line sets (see :func:`build_parser` for the meaning of each)."""

    autopilot: str = "px4"
    px4_version: str = "1.15"
    api: str = "udpout://127.0.0.1:14540"
    gcs: str | None = "udpout://127.0.0.1:14550"
    truth: str | None = None
    vehicle: str = "config/vehicles/quad_x.toml"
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

    def __post_init__(self) -> None:
        if self.autopilot not in ("px4", "ardupilot"):
            raise ValueError(f"--autopilot must be px4 or ardupilot, got {self.autopilot!r}")
        if self.px4_version not in ("1.13", "1.15"):
            raise ValueError(f"--px4-version must be 1.13 or 1.15, got {self.px4_version!r}")
        if not (self.speedup > 0.0):
            raise ValueError(f"--speedup must be > 0 (or 'max'), got {self.speedup}")
        if not 200.0 <= self.physics_hz <= 20000.0:
            raise ValueError(f"--physics-hz must be in [200, 20000], got {self.physics_hz}")
        if not 100.0 <= self.rate_loop_hz <= self.physics_hz:
            raise ValueError(f"--rate-loop-hz must be in [100, physics-hz], got {self.rate_loop_hz}")
        if not (0.0 < self.ft_rate <= 1000.0 and 0.0 < self.truth_rate <= 1000.0):
            raise ValueError("--ft-rate and --truth-rate must be in (0, 1000] Hz")
        for role in ("api", "gcs", "truth"):
            url = getattr(self, role)
            if url is not None:
                try:
                    parse_url(url)
                except ValueError as exc:
                    raise ValueError(f"--{role}: {exc}") from None


@dataclass
class Stream:
    interval: float
    next_t: float


class EmuLink:
    """One MAVLink link of the emulator: its connection, stream table and fault injectors."""

    def __init__(self, role: str, index: int, url: LinkUrl) -> None:
        self.role = role
        self.index = index
        self.url = url
        self.conn: MavlinkConnection | None = None
        self.streams: dict[str, Stream] = {}
        self.fault_out: FaultInjector | None = None
        self.fault_in: FaultInjector | None = None

    def set_rate(self, name: str, hz: float, now: float) -> None:
        if hz <= 0.0:
            self.streams.pop(name, None)
        else:
            old = self.streams.get(name)
            iv = 1.0 / hz
            self.streams[name] = Stream(iv, now + (0.0 if old is None else min(iv, max(0.0, old.next_t - now))))


@dataclass
class Counters:
    """Emulator-level counters (the codec's and the autopilot's are added by :meth:`Emulator.stats`)."""

    other_target: int = 0
    other_component: int = 0
    ignored_messages: int = 0
    bad_command_params: int = 0
    commands: int = 0
    commands_unsupported: int = 0
    forwarded: int = 0
    statustexts: int = 0
    params_refused: int = 0


# ------------------------------------------------------------------------------------------------ emulator
class Emulator:
    """The emulator (see the module docstring). Create, ``await start()``, then ``await run()``.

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
        self.rng = random.Random(cfg.seed)
        self.dt = 1.0 / cfg.physics_hz
        self.n_ctrl = max(1, round(cfg.physics_hz / cfg.rate_loop_hz))
        boot = BOOT_PROFILES[(cfg.autopilot, cfg.real_boot)]
        if cfg.boot:
            unknown = set(cfg.boot) - set(boot.__dict__)
            if unknown:
                raise ValueError(f"--boot: unknown stage(s) {sorted(unknown)}; stages: {sorted(boot.__dict__)}")
            boot = BootProfile(**{**boot.__dict__, **cfg.boot})
        if cfg.autopilot == "px4":
            self.ap: Autopilot = PX4(self.airframe, boot, self.dt, self.n_ctrl, version=cfg.px4_version)
        else:
            self.ap = ArduCopter(self.airframe, boot, self.dt, self.n_ctrl)
        for name, value in cfg.params.items():
            why = self.ap.params.set(name, value)
            if why:
                raise ValueError(f"--param {name}={value}: {why}")
        self.home = HOMES[cfg.autopilot]
        w = self.world
        start = BodyState.from_euler(position=w.start_position, euler=(0.0, 0.0, w.start_yaw))
        self.body = RigidBody(RigidBodyParams.from_airframe(self.airframe), start)
        self.rotors = QuadRotors.from_airframe(self.airframe)
        self.ground = Ground()
        self.contact = ToolContact(w.contact, w.ceiling) if w.ceiling is not None else None
        self.scripted = wrenches_from_tables(w.wrench_tables)
        self.wrench = sum_wrenches(self.ground, self.contact, self.scripted)
        self.estimator = Estimator(cfg.sensors, random.Random(cfg.seed + 1))
        self.ft = ForceTorqueSensor(cfg.sensors.ft_noise, random.Random(cfg.seed + 2))
        self.t = 0.0
        self.k = 0
        self.est = Estimate(start.position, start.velocity, start.quaternion, start.rates)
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
        self._t0_wall = 0.0
        self._t0_sim = 0.0
        self._handle: asyncio.Handle | None = None
        self.wall_start = 0.0
        self.cpu_start = 0.0

    # ------------------------------------------------------------------ setup
    async def start(self) -> dict[str, Any]:
        """Open the links; returns the ready information (also printed by :func:`main`)."""
        cfg = self.cfg
        roles = [("api", cfg.api), ("gcs", cfg.gcs)]
        info: dict[str, Any] = {"autopilot": cfg.autopilot}
        if cfg.autopilot == "px4":
            info["px4_version"] = cfg.px4_version
        for index, (role, url) in enumerate(roles):
            if url is None:
                continue
            link = EmuLink(role, index, parse_url(url))
            await self._open(link)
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
                    rate_loop_hz=cfg.physics_hz / self.n_ctrl, seed=cfg.seed)
        self._recompute_next()
        return info

    async def _open(self, link: EmuLink) -> None:
        conn = await open_mavlink(link.url, SYSID, COMPID, lambda m, p, lk=link: self._on_message(lk, m, p))
        link.conn = conn
        cfg = self.cfg
        if link.role in ("api", "gcs"):
            rates = dict(DEFAULT_RATES[(cfg.autopilot, link.role)])
            rates.update(cfg.rates.get(link.role, {}))
            if link.role != "api":
                rates.pop("FT_SENSOR", None)
            if "FT_SENSOR" in rates and link.role == "api" and cfg.autopilot == "px4":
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
        self._t0_wall = self._loop.time()
        self._t0_sim = self.t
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
        now_w = loop.time()
        sp = self.cfg.speedup
        if math.isinf(sp):
            target = self.t + 0.02
        else:
            target = self._t0_sim + (now_w - self._t0_wall) * sp
            if target - self.t > 0.25 * max(1.0, sp):  # fell behind (CPU starved): slow down, don't burst
                self._t0_sim, self._t0_wall = self.t, now_w
                target = self.t + self.cfg.tick_s * sp
        try:
            while self.t + 0.5 * self.dt <= target:
                self.step()
                if self.cfg.duration is not None and self.t >= self.cfg.duration:
                    self.stop()
                    return
        except Exception as exc:  # never die silently inside a callback
            print(f"emulator: internal error at t = {self.t:.3f} s: {exc!r}", file=sys.stderr)
            if self._done is not None and not self._done.done():
                self._done.set_exception(exc)
            return
        if math.isinf(sp):
            self._handle = loop.call_soon(self._tick)
        else:
            self._handle = loop.call_at(now_w + self.cfg.tick_s, self._tick)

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
            self.commands = self.ap.control(self.t, self.est, self.ground.in_contact(pos))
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
                    st.next_t += st.interval
                    if st.next_t <= t:
                        st.next_t = t + st.interval
                    self._emit(link, name)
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

    def _send_frame(self, link: EmuLink, frame: bytes, peer: Peer | None = None) -> None:
        conn = link.conn
        if conn is None:
            return
        fi = link.fault_out
        if fi is None or (not fi.spec.active and not fi.extra_cuts):
            conn.send_frame(frame, peer)
            return
        for rt in fi.process(self.t):
            if rt <= self.t:
                conn.send_frame(frame, peer)
            else:
                self.schedule(rt, lambda c=conn, f=frame, p=peer: c.send_frame(f, p))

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

    # ------------------------------------------------------------------ messages out
    def _emit(self, link: EmuLink, name: str) -> None:
        msg = self.build(link.conn.mav, name)  # type: ignore[union-attr]
        if msg is not None:
            self._send(link, msg)

    def build(self, m: Any, name: str) -> Any | None:
        """The message ``name`` now, built with the pymavlink ``MAVLink`` object ``m`` (None when the boot stage
        or the personality does not provide it)."""
        ap, t = self.ap, self.t
        if name == "HEARTBEAT":
            base, custom, status = ap.heartbeat(t)
            return m.heartbeat_encode(ap.mav_type, ap.mav_autopilot, base, custom, status, 3)
        if name in ("TRUTH", "EMUSTATS"):
            return self._truth_msg(m, name)
        if t < ap.boot.telemetry:
            return None
        if name in _NEEDS_POSITION and not ap.position_valid(t):
            return None
        if name in ("LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "ODOMETRY") and t < ap.boot.local_position:
            return None
        if name == "ODOMETRY" and ap.name != "px4":
            return None
        tb = int(t * 1000.0) & 0xFFFFFFFF
        tu = int(t * 1e6)
        e = self.est
        if name == "ATTITUDE":
            r, p, y = euler_from_quat(e.quaternion)
            return m.attitude_encode(tb, r, p, y, *e.rates)
        if name == "ATTITUDE_QUATERNION":
            return m.attitude_quaternion_encode(tb, *e.quaternion, *e.rates, [0.0, 0.0, 0.0, 0.0])
        if name == "LOCAL_POSITION_NED":
            return m.local_position_ned_encode(tb, *e.position, *e.velocity)
        if name == "GLOBAL_POSITION_INT":
            lat, lon, alt = self._global(e.position)
            yaw = euler_from_quat(e.quaternion)[2]
            hdg = round(math.degrees(yaw) * 100.0) % 36000
            v = e.velocity
            return m.global_position_int_encode(tb, lat, lon, int(alt * 1000), int(-e.position[2] * 1000),
                                                _i16(v[0] * 100), _i16(v[1] * 100), _i16(v[2] * 100), hdg)
        if name == "ODOMETRY":
            cov = [_NAN] + [0.0] * 20
            return m.odometry_encode(tu, 1, 1, *e.position, list(e.quaternion), *e.velocity, *e.rates,
                                     cov, cov, 0, 6, 100)
        if name == "HIGHRES_IMU":
            return self._imu(m, tu)
        if name == "SYS_STATUS":
            sensors = 1 | 2 | 4 | 8 | 32 | 0x8000 | 0x10000000
            armable, _ = ap.is_armable(t)
            health = sensors if armable else sensors & ~0x10000000
            return m.sys_status_encode(sensors, sensors, health, 150, 16200, -1, 100, 0, 0, 0, 0, 0, 0)
        if name == "EXTENDED_SYS_STATE":
            return m.extended_sys_state_encode(0, ap.landed_state())
        if name == "SERVO_OUTPUT_RAW":
            pwm = [int(1000 + 1000 * c) if ap.armed else 1000 for c in ap.motor_commands] + [0] * 4
            return m.servo_output_raw_encode(tu & 0xFFFFFFFF, 0, *pwm)
        if name == "ACTUATOR_OUTPUT_STATUS":
            return m.actuator_output_status_encode(tu, 0xF, list(ap.motor_commands) + [0.0] * 28)
        if name == "HOME_POSITION":
            lat, lon, alt = self.home
            return m.home_position_encode(int(lat * 1e7), int(lon * 1e7), int(alt * 1000), 0.0, 0.0, 0.0,
                                          [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, tu)
        if name == "TIMESYNC":
            return m.timesync_encode(0, int(t * 1e9))
        if name == "FT_SENSOR":
            return self._ft_msg(m, tu)
        return None

    def _global(self, pos: tuple[float, float, float]) -> tuple[int, int, float]:
        lat0, lon0, alt0 = self.home
        R = 6378137.0
        lat = lat0 + math.degrees(pos[0] / R)
        lon = lon0 + math.degrees(pos[1] / (R * math.cos(math.radians(lat0))))
        return int(lat * 1e7), int(lon * 1e7), alt0 - pos[2]

    def _imu(self, m: Any, tu: int) -> Any:
        s = self.body.flat
        w, x, y, z = s[6], s[7], s[8], s[9]
        ax, ay, az = self.accel_world
        az -= self.airframe.gravity
        # R^T a: specific force in body FRD
        fx = (1 - 2 * (y * y + z * z)) * ax + 2 * (x * y + w * z) * ay + 2 * (x * z - w * y) * az
        fy = 2 * (x * y - w * z) * ax + (1 - 2 * (x * x + z * z)) * ay + 2 * (y * z + w * x) * az
        fz = 2 * (x * z + w * y) * ax + 2 * (y * z - w * x) * ay + (1 - 2 * (x * x + y * y)) * az
        e = self.est
        alt = self.home[2] - e.position[2]
        p_hpa = 1013.25 * (1.0 - 2.25577e-5 * alt) ** 5.25588
        return m.highres_imu_encode(tu, fx, fy, fz, *e.rates, 0.21, 0.0, 0.42, p_hpa, 0.0, alt, 25.0, 0x1FFF, 0)

    def _ft_reading(self) -> tuple[float, float, float, float, float, float]:
        if self.contact is None:
            return self.ft.measure((0.0, 0.0, 0.0))
        s = self.body.flat
        rd = self.contact.reading((s[0], s[1], s[2]), (s[3], s[4], s[5]), (s[6], s[7], s[8], s[9]),
                                  (s[10], s[11], s[12]))
        return self.ft.measure(rd.force_tip_body)

    def _ft_msg(self, m: Any, tu: int) -> Any:
        data = list(self._ft_reading()) + [0.0] * 52
        return m.debug_float_array_encode(tu, b"FT_SENSOR", 1, data)

    def truth(self) -> dict[str, Any]:
        """The true state and the autopilot's status now (in-process API)."""
        s = self.body.flat
        ap = self.ap
        return {
            "t": self.t, "position": s[0:3], "velocity": s[3:6], "quaternion": s[6:10], "rates": s[10:13],
            "armed": ap.armed, "landed": ap.landed, "mode": ap.mode, "custom_mode": ap.mode_number(ap.mode),
            "last_setpoint_time": ap.setpoint.t if ap.setpoint is not None else None,
            "failsafe_time": ap.failsafe_time, "estimate_position": self.est.position,
            "motor_commands": list(ap.motor_commands),
        }

    def stats(self) -> dict[str, int]:
        """All counters: codec (summed over links), emulator, autopilot, faults."""
        out: dict[str, int] = {}
        for link in self._all_links():
            cs = link.conn.codec.stats  # type: ignore[union-attr]
            for k in ("received", "bad_crc", "garbage", "unknown_id"):
                out[k] = out.get(k, 0) + getattr(cs, k)
            for fi, d in ((link.fault_out, "out"), (link.fault_in, "in")):
                if fi is not None:
                    for k, v in fi.stats.__dict__.items():
                        out[f"fault_{d}_{k}"] = out.get(f"fault_{d}_{k}", 0) + v
        out.update(self.counters.__dict__)
        out.update(self.ap.counters.__dict__)
        return out

    STATS_ORDER: ClassVar[tuple[str, ...]] = (
        "received", "bad_crc", "garbage", "unknown_id", "other_target", "other_component", "ignored_messages",
        "bad_command_params", "commands", "commands_unsupported", "forwarded", "statustexts", "params_refused",
        "setpoints_accepted", "setpoints_rejected", "setpoints_ignored_mode", "setpoints_unsupported",
        "commands_refused", "failsafes", "fault_out_lost", "fault_out_cut", "fault_out_duplicated",
        "fault_out_reordered", "fault_in_lost", "fault_in_cut", "fault_in_duplicated", "fault_in_reordered",
    )

    def stats_vector(self) -> list[float]:
        """The counters in :attr:`STATS_ORDER` (the EMUSTATS DEBUG_FLOAT_ARRAY)."""
        st = self.stats()
        return [float(st.get(k, 0)) for k in self.STATS_ORDER]

    def _truth_msg(self, m: Any, name: str) -> Any:
        tu = int(self.t * 1e6)
        if name == "EMUSTATS":
            v = self.stats_vector()
            return m.debug_float_array_encode(tu, b"EMUSTATS", 3, v + [0.0] * (58 - len(v)))
        s = self.body.flat
        ap = self.ap
        ft = self._ft_reading()
        data = [*s, float(ap.armed), float(ap.landed), float(ap.mode_number(ap.mode)),
                ap.setpoint.t if ap.setpoint is not None else _NAN,
                ap.failsafe_time if ap.failsafe_time is not None else _NAN, ft[0], ft[1], ft[2], self.t]
        return m.debug_float_array_encode(tu, b"TRUTH", 2, data + [0.0] * (58 - len(data)))

    # ------------------------------------------------------------------ messages in
    def _on_message(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        fi = link.fault_in
        if fi is None or (not fi.spec.active and not fi.extra_cuts):
            self._dispatch(link, msg, peer)
            return
        for rt in fi.process(self.t):
            if rt <= self.t:
                self._dispatch(link, msg, peer)
            else:
                self.schedule(rt, lambda lk=link, ms=msg, p=peer: self._dispatch(lk, ms, p))

    def _dispatch(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        try:
            self._handle_message(link, msg, peer)
        except Exception as exc:  # bad input must never crash the emulator
            self.counters.ignored_messages += 1
            print(f"emulator: refused {msg.get_type()} from {peer}: {exc!r}", file=sys.stderr)

    def _handle_message(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        mtype = msg.get_type()
        if link.role == "truth":
            if mtype == "COMMAND_LONG" and msg.command == EMU_CMD_CUT_LINK:
                self._truth_command(link, msg, peer)
            return
        if msg.get_srcSystem() == SYSID and msg.get_srcComponent() == COMPID:
            return  # our own frames looped back
        ts = getattr(msg, "target_system", None)
        if ts is None or ts != SYSID:
            self._forward(link, msg)
        if ts is not None and ts not in (0, SYSID):
            self.counters.other_target += 1
            return
        tc = getattr(msg, "target_component", None)
        if tc is not None and tc not in (0, COMPID) and mtype != "PARAM_REQUEST_LIST":
            self.counters.other_component += 1
            return
        handler = self._HANDLERS.get(mtype)
        if handler is None:
            if mtype not in ("HEARTBEAT", "SYSTEM_TIME", "RADIO_STATUS", "STATUSTEXT", "COMMAND_ACK"):
                self.counters.ignored_messages += 1
            return
        handler(self, link, msg, peer)

    def _forward(self, link: EmuLink, msg: Any) -> None:
        frame = bytes(msg.get_msgbuf())
        for other in self.links:
            if other is not link:
                self._send_frame(other, frame)
                self.counters.forwarded += 1

    def _truth_command(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        idx, dur = msg.param1, msg.param2
        target = next((lk for lk in self.links if lk.index == int(idx)), None) if math.isfinite(idx) else None
        ok = target is not None and math.isfinite(dur) and dur > 0
        if ok:
            for fi in (target.fault_out, target.fault_in):  # type: ignore[union-attr]
                if fi is not None:
                    fi.cut(self.t, self.t + dur)
        self._send(link, link.conn.mav.command_ack_encode(  # type: ignore[union-attr]
            msg.command, Result.ACCEPTED if ok else Result.DENIED, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()),
            peer)

    # --- handlers
    def _h_attitude_target(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        tb = attitude_target_thrust_body(msg)
        why = self.ap.attitude_target(
            int(msg.type_mask), tuple(msg.q), (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate),
            msg.thrust, tb, self.t)
        if why:
            self.text(Severity.WARNING, why, link, key=f"sp:{why[:20]}")
        self._recompute_next()

    def _h_actuator_target(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        why = self.ap.actuator_target(int(msg.group_mlx), list(msg.controls), self.t)
        if why:
            self.text(Severity.WARNING, why, link, key=f"act:{why[:20]}")

    def _h_command_long(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
        self._command(link, peer, msg, int(msg.command), params)

    def _h_command_int(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.x * 1e-7, msg.y * 1e-7, msg.z]
        self._command(link, peer, msg, int(msg.command), params)

    def _ack(self, link: EmuLink, peer: Peer, msg: Any, command: int, result: int) -> None:
        m = link.conn.mav  # type: ignore[union-attr]
        ack = m.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent())
        self._send(link, ack, peer)
        if self.ap.name == "px4":  # PX4 sends each COMMAND_ACK twice
            self._send(link, m.command_ack_encode(command, result, 0, 0, msg.get_srcSystem(),
                                                  msg.get_srcComponent()), peer)

    def _command(self, link: EmuLink, peer: Peer, msg: Any, cmd: int, p: list[float]) -> None:
        self.counters.commands += 1
        result, text = self._do_command(link, peer, msg, cmd, p)
        if _DEBUG:
            print(f"emulator: t={self.t:.3f} command {cmd} {p} -> {result} {text}", file=sys.stderr)
        self._ack(link, peer, msg, cmd, result)
        if text:
            sev = Severity.CRITICAL if result not in (Result.ACCEPTED, Result.IN_PROGRESS) else Severity.INFO
            self.text(sev, text, link, key=f"cmd:{cmd}:{text[:20]}")
        self._drain_texts()
        self._recompute_next()

    def _do_command(self, link: EmuLink, peer: Peer, msg: Any, cmd: int, p: list[float]) -> tuple[int, str | None]:
        ap, t = self.ap, self.t
        # parameters that must be finite; NaN in the others means "unused / default" (MAVLink), read as 0
        needs = {400: 1, 176: 2, 511: 2, 512: 1, 520: 1, 22: 0, 21: 0, 20: 0, 410: 0}
        if cmd in needs and not all(math.isfinite(v) for v in p[: needs[cmd]]):
            self.counters.bad_command_params += 1
            return Result.DENIED, f"Command {cmd} refused: NaN/Inf parameter"
        if any(math.isinf(v) for v in p):
            self.counters.bad_command_params += 1
            return Result.DENIED, f"Command {cmd} refused: infinite parameter"
        p = [v if math.isfinite(v) or i == 6 else 0.0 for i, v in enumerate(p)]
        if cmd == 400:  # COMPONENT_ARM_DISARM
            if p[0] not in (0.0, 1.0):
                self.counters.bad_command_params += 1
                return Result.DENIED, "Arm command refused: param1 must be 0 or 1"
            return ap.arm(p[0] == 1.0, int(p[1]) == 21196, t)
        if cmd == 176:  # DO_SET_MODE
            return ap.set_mode_request(p[0], p[1], p[2], t)
        if cmd == 511:  # SET_MESSAGE_INTERVAL
            return self._set_interval(link, int(p[0]), p[1])
        if cmd in (512, 520, 410):  # REQUEST_MESSAGE, REQUEST_AUTOPILOT_CAPABILITIES, GET_HOME_POSITION
            mid = int(p[0]) if cmd == 512 else (148 if cmd == 520 else 242)
            return self._request_message(link, peer, mid)
        if cmd == 22:  # NAV_TAKEOFF
            if not hasattr(ap, "takeoff"):
                return Result.UNSUPPORTED, None
            return ap.takeoff(p[6], self.home[2], t)  # type: ignore[attr-defined]
        if cmd == 21:  # NAV_LAND
            return (ap.switch("AUTO.LAND", t) if ap.name == "px4"  # type: ignore[attr-defined]
                    else ap.switch_number(9, t))  # type: ignore[attr-defined]
        if cmd == 20:  # NAV_RETURN_TO_LAUNCH
            return (ap.switch("AUTO.RTL", t) if ap.name == "px4"  # type: ignore[attr-defined]
                    else ap.switch_number(6, t))  # type: ignore[attr-defined]
        self.counters.commands_unsupported += 1
        return Result.UNSUPPORTED, None

    def _set_interval(self, link: EmuLink, mid: int, interval_us: float) -> tuple[int, str | None]:
        name = ID_STREAMS.get(mid)
        odometry_missing = name == "ODOMETRY" and self.ap.name != "px4"
        if name is None or odometry_missing or (name == "FT_SENSOR" and link.role != "api"):
            self.counters.commands_unsupported += 1
            return Result.UNSUPPORTED, None
        if interval_us < 0:
            link.set_rate(name, 0.0, self.t)
        elif interval_us == 0:
            default = DEFAULT_RATES[(self.ap.name, link.role)].get(name, DEFAULT_RATES[("px4", "api")].get(name, 1))
            link.set_rate(name, default, self.t)
        else:
            link.set_rate(name, min(1e6 / interval_us, self.cfg.physics_hz / self.n_ctrl), self.t)
        return Result.ACCEPTED, None

    def _request_message(self, link: EmuLink, peer: Peer, mid: int) -> tuple[int, str | None]:
        m = link.conn.mav  # type: ignore[union-attr]
        if mid == 148:
            ap = self.ap
            caps = 1 | 2 | 4 | 8 | 128 | 256 | 8192 | (16 if ap.name == "ardupilot" else 0) | 0x8000
            av = m.autopilot_version_encode(
                caps, ap.flight_sw_version, 0, 0, 0, b"\x00" * 8, b"\x00" * 8, b"\x00" * 8,  # type: ignore[attr-defined]
                0x26AC if ap.name == "px4" else 0x1209, 0x10 if ap.name == "px4" else 0x5740, 0x4242, [0] * 18)
            self.schedule(self.t, lambda: self._send(link, av, peer))  # after the COMMAND_ACK, as the real ones
            return Result.ACCEPTED, None
        name = ID_STREAMS.get(mid)
        if name is None:
            self.counters.commands_unsupported += 1
            return Result.UNSUPPORTED, None
        msg = self.build(m, name)
        if msg is None:
            return Result.TEMPORARILY_REJECTED if mid == 242 else Result.FAILED, None
        self.schedule(self.t, lambda: self._send(link, msg, peer))
        return Result.ACCEPTED, None

    def _h_set_mode(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        cm = int(msg.custom_mode)
        ap = self.ap
        if ap.name == "px4":
            res, text = ap.set_mode_request(msg.base_mode | 1, (cm >> 16) & 0xFF, (cm >> 24) & 0xFF, self.t)
        else:
            res, text = ap.set_mode_request(msg.base_mode | 1, cm, 0, self.t)
            self._ack(link, peer, msg, 11, res)  # ArduPilot acknowledges SET_MODE as command 11
        if text:
            self.text(Severity.CRITICAL, text, link)

    def _h_request_data_stream(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        if self.ap.name != "ardupilot":
            self.counters.ignored_messages += 1
            return
        sid = int(msg.req_stream_id)
        hz = float(msg.req_message_rate) if msg.start_stop else 0.0
        groups = list(DATA_STREAM_GROUPS) if sid == 0 else [sid]
        for g in groups:
            for name in DATA_STREAM_GROUPS.get(g, ()):
                link.set_rate(name, hz, self.t)
        self._recompute_next()

    def _param_value(self, link: EmuLink, peer: Peer | None, name: str) -> None:
        pt = self.ap.params
        spec = pt.specs[name]
        value = to_wire(pt[name], spec.ptype, bytewise=self.ap.name == "px4")
        self._send(link, link.conn.mav.param_value_encode(  # type: ignore[union-attr]
            name.encode(), value, spec.ptype, len(pt), pt.index(name)), peer)

    def _h_param_request_list(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        for name in self.ap.params.names:
            self._param_value(link, peer, name)

    def _h_param_request_read(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        pt = self.ap.params
        idx = int(msg.param_index)
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        if idx >= 0:
            if idx >= len(pt):
                self.counters.params_refused += 1
                return
            name = pt.names[idx]
        if name not in pt:
            self.counters.params_refused += 1
            self.text(Severity.WARNING, f"Parameter {name[:16]} not found", link)
            return
        self._param_value(link, peer, name)

    def _h_param_set(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        pt = self.ap.params
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode(errors="replace")
        if name not in pt:
            self.counters.params_refused += 1
            self.text(Severity.WARNING, f"Parameter {name[:16]} not found", link)
            return
        value = from_wire(msg.param_value, int(msg.param_type), bytewise=self.ap.name == "px4")
        why = pt.set(name, value)
        if why:
            self.counters.params_refused += 1
            self.text(Severity.WARNING, f"Param refused: {why}"[:50], link)
        if name in ("MPC_THR_HOVER", "MOT_THST_HOVER"):
            self.ap.pos_ctrl.hover_thrust = self.ap.hover_param()
        self._param_value(link, None, name)  # echo the (new or unchanged) value to every peer of the link

    def _h_mission_request_list(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        mt = int(getattr(msg, "mission_type", 0))
        self._send(link, link.conn.mav.mission_count_encode(  # type: ignore[union-attr]
            msg.get_srcSystem(), msg.get_srcComponent(), 0, mt), peer)

    def _h_timesync(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        if msg.tc1 == 0:
            self._send(link, link.conn.mav.timesync_encode(int(self.t * 1e9), msg.ts1), peer)  # type: ignore[union-attr]

    def _h_ping(self, link: EmuLink, msg: Any, peer: Peer) -> None:
        if msg.target_system == 0 and msg.target_component == 0:
            self._send(link, link.conn.mav.ping_encode(  # type: ignore[union-attr]
                msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()), peer)

    _HANDLERS: ClassVar[dict[str, Callable[..., None]]] = {
        "SET_ATTITUDE_TARGET": _h_attitude_target,
        "SET_ACTUATOR_CONTROL_TARGET": _h_actuator_target,
        "COMMAND_LONG": _h_command_long,
        "COMMAND_INT": _h_command_int,
        "SET_MODE": _h_set_mode,
        "REQUEST_DATA_STREAM": _h_request_data_stream,
        "PARAM_REQUEST_LIST": _h_param_request_list,
        "PARAM_REQUEST_READ": _h_param_request_read,
        "PARAM_SET": _h_param_set,
        "MISSION_REQUEST_LIST": _h_mission_request_list,
        "TIMESYNC": _h_timesync,
        "PING": _h_ping,
    }


def _i16(v: float) -> int:
    return max(-32768, min(32767, round(v)))


# ------------------------------------------------------------------------------------------------ CLI
def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m sim",
        description="MAVLink 2 emulator of a PX4 or ArduPilot quadrotor (no SITL, no hardware).",
        epilog="Prints one line 'EMULATOR READY {json}' once serving. Stop with Ctrl-C / SIGTERM.",
    )
    p.add_argument("--autopilot", choices=("px4", "ardupilot"), default="px4")
    p.add_argument("--px4-version", choices=("1.13", "1.15"), default="1.15",
                   help="reported in AUTOPILOT_VERSION; 1.13 obeys SET_ACTUATOR_CONTROL_TARGET, 1.15 drops it")
    p.add_argument("--api", default="udpout://127.0.0.1:14540", help="API (companion) link URL")
    p.add_argument("--gcs", default="udpout://127.0.0.1:14550", help="GCS link URL, or 'none'")
    p.add_argument("--truth", default=None, help="truth link URL for tests (e.g. udpin://127.0.0.1:0)")
    p.add_argument("--vehicle", default="config/vehicles/quad_x.toml", help="vehicle file (TOML)")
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
    p.add_argument("--noise", action="store_true", help="typical sensor noise on the reported state")
    p.add_argument("--wander", type=float, default=0.0, help="position estimate wander std [m] (PX4 SIH: ~0.7)")
    p.add_argument("--latency", type=float, default=0.0, help="estimate latency [s]")
    p.add_argument("--ft-rate", type=float, default=100.0, help="FT_SENSOR rate on the API link [Hz]")
    p.add_argument("--truth-rate", type=float, default=50.0, help="TRUTH rate on the truth link [Hz]")
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE", help="initial parameter value")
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
    return EmulatorConfig(
        autopilot=a.autopilot, px4_version=a.px4_version, api=a.api,
        gcs=None if a.gcs.lower() == "none" else a.gcs, truth=a.truth, vehicle=a.vehicle, world=a.world,
        speedup=speed, seed=a.seed, physics_hz=a.physics_hz, rate_loop_hz=a.rate_loop_hz, real_boot=a.real_boot,
        boot=boot,
        rates=rates, faults=faults, sensors=sensors, ft_rate=a.ft_rate, truth_rate=a.truth_rate, params=params,
        duration=a.duration,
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
