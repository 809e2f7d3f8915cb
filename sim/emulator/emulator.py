"""The emulator assembled: one :class:`~sim.emulator.core.Vehicle`, its :class:`~sim.scheduler.Scheduler` and
:class:`~sim.emulator.runner.Runner`, and the link sides that drive it (the MAVLink side, always).

:class:`Emulator` is what the command line (:mod:`sim.emulator.cli`) and in-process tests use: create it,
``await start()``, then ``await run()``; or step it by hand with :meth:`Emulator.step`."""

from __future__ import annotations

import math
from typing import Any

from offboard.config.airframe import Airframe
from offboard.link.signing import load_key
from sim.autopilot.core import Autopilot
from sim.contact import ToolContact
from sim.emulator.config import EmulatorConfig
from sim.emulator.core import Plant, Vehicle
from sim.emulator.defs import STATS_ORDER, Counters
from sim.emulator.mavlink.links import EmuLink
from sim.emulator.mavlink.protocol import Protocol
from sim.emulator.mavlink.side import MavlinkSide
from sim.emulator.mavlink.telemetry import Telemetry
from sim.emulator.runner import Runner
from sim.emulator.world import ToolLoad, World
from sim.emulator.zenoh.side import ZenohSide
from sim.rigid_body import RigidBody
from sim.rotors import QuadRotors
from sim.scheduler import Scheduler

__all__ = ["Emulator"]


class Emulator:
    """The emulator (see :mod:`sim.emulator`). Create, ``await start()``, then ``await run()``.

    Its parts: ``vehicle`` (:class:`~sim.emulator.core.Vehicle`: the plant, the autopilot ``ap``, the sensors,
    the clock), ``scheduler`` (pacing and lockstep), ``runner`` (the run loop) and ``mavlink``
    (:class:`~sim.emulator.mavlink.side.MavlinkSide`: ``links``, ``protocol``, ``telemetry``). The vehicle's
    usual names (``t``, ``k``, ``dt``, ``ap``, ``body`` ...) are read through to it.

    Parameters
    ----------
    cfg : EmulatorConfig
    airframe : Airframe, optional
        Overrides ``cfg.vehicle``.
    world : World, optional
        Overrides ``cfg.world``.
    """

    STATS_ORDER = STATS_ORDER

    def __init__(self, cfg: EmulatorConfig, airframe: Airframe | None = None, world: World | None = None) -> None:
        self.cfg = cfg
        self.vehicle = Vehicle(cfg, airframe, world)
        self.scheduler = Scheduler(cfg.speedup, cfg.tick_s, cfg.lockstep, cfg.lockstep_timeout, cfg.client_delay,
                                   engaged=cfg.lockstep_at_boot)
        self.runner = Runner(self.vehicle, self.scheduler)
        signing_key = load_key(cfg.signing_key) if cfg.signing_key else None  # SigningError: a ValueError
        self.mavlink = MavlinkSide(self.vehicle, self.runner, self.stats, signing_key)
        self.vehicle.sides.append(self.mavlink)
        self.runner.attach(self.mavlink, gate=True)
        self.zenoh: ZenohSide | None = None
        if cfg.zenoh is not None:  # PX4's Zenoh bridge beside the MAVLink side; its samples are lockstep's clock
            self.zenoh = ZenohSide(self.vehicle, self.runner, cfg.zenoh, cfg.zenoh_stall, lockstep=cfg.lockstep,
                                   clock=cfg.zenoh_lockstep_clock)
            self.vehicle.sides.append(self.zenoh)
            self.runner.attach(self.zenoh)

    # ------------------------------------------------------------------ the vehicle's parts, read through
    @property
    def t(self) -> float:
        """Simulated time [s]."""
        return self.vehicle.t

    @property
    def k(self) -> int:
        return self.vehicle.k

    @property
    def dt(self) -> float:
        return self.vehicle.dt

    @property
    def n_ctrl(self) -> int:
        return self.vehicle.n_ctrl

    @property
    def ap(self) -> Autopilot:
        return self.vehicle.ap

    @property
    def airframe(self) -> Airframe:
        return self.vehicle.airframe

    @property
    def world(self) -> World:
        return self.vehicle.world

    @property
    def plant(self) -> Plant:
        return self.vehicle.plant

    @property
    def body(self) -> RigidBody:
        return self.vehicle.body

    @property
    def rotors(self) -> QuadRotors:
        return self.vehicle.rotors

    @property
    def contact(self) -> ToolContact | None:
        return self.vehicle.contact

    @property
    def tool_load(self) -> ToolLoad | None:
        return self.vehicle.tool_load

    @property
    def home(self) -> tuple[float, float, float]:
        return self.vehicle.home

    @property
    def real_world(self) -> Any:
        return self.vehicle.real_world

    @property
    def counters(self) -> Counters:
        return self.vehicle.counters

    @property
    def links(self) -> list[EmuLink]:
        return self.mavlink.links.links

    @property
    def protocol(self) -> Protocol:
        return self.mavlink.protocol

    @property
    def telemetry(self) -> Telemetry:
        return self.mavlink.telemetry

    @property
    def max_stream_hz(self) -> float:
        """Fastest a stream can run [Hz]: once per control loop."""
        return self.mavlink.protocol.max_stream_hz

    @property
    def wall_start(self) -> float:
        return self.runner.wall_start

    @property
    def cpu_start(self) -> float:
        return self.runner.cpu_start

    def step(self) -> None:
        """One physics step (:meth:`sim.emulator.core.Vehicle.step`)."""
        self.vehicle.step()

    def build(self, m: Any, name: str) -> Any | None:
        """The MAVLink message ``name`` now (:meth:`sim.emulator.mavlink.telemetry.Telemetry.build`)."""
        return self.mavlink.telemetry.build(m, name)

    def truth(self) -> dict[str, Any]:
        """The true state and the autopilot's status now (in-process API)."""
        return self.mavlink.telemetry.truth()

    def stats(self) -> dict[str, float]:
        """All counters: the links' (codec summed over links, signing, faults), the emulator's, the autopilot's,
        lockstep's (``lockstep_wait_s`` the wall time [s] spent waiting, the others counts)."""
        out = self.mavlink.stats()
        out.update(self.vehicle.counters.__dict__)
        out.update(self.vehicle.ap.counters.__dict__)
        out.update(self.scheduler.stats.__dict__)
        if self.zenoh is not None:
            out.update(self.zenoh.counters.__dict__)
        return out

    def stats_vector(self) -> list[float]:
        """The counters in :data:`~sim.emulator.defs.STATS_ORDER` (the EMUSTATS array)."""
        return self.mavlink.telemetry.stats_vector()

    # ------------------------------------------------------------------ running
    async def start(self) -> dict[str, Any]:
        """Open the links; returns the ready information (also printed by :func:`sim.emulator.cli.main`)."""
        cfg = self.cfg
        info: dict[str, Any] = {"autopilot": cfg.autopilot}
        if cfg.autopilot == "px4":
            info["px4_version"] = cfg.px4_version
        if self.mavlink.signing_key is not None:
            info["signing"] = self.mavlink.signing_key.fingerprint
        await self.mavlink.start(info)
        if self.zenoh is not None:
            await self.zenoh.start(info)
            # one client on two transports: what it sends after an answer (on either) acts at the next wait
            api = next((lk.conn for lk in self.mavlink.links.links if lk.role == "api" and lk.conn is not None), None)
            self.runner.also_hold = [self.zenoh, *([api] if api is not None else [])]
            if cfg.lockstep:
                info["zenoh_lockstep_clock"] = cfg.zenoh_lockstep_clock
        info.update(speedup=cfg.speedup if math.isfinite(cfg.speedup) else "max", physics_hz=cfg.physics_hz,
                    rate_loop_hz=cfg.physics_hz / self.vehicle.n_ctrl, seed=cfg.seed, lockstep=cfg.lockstep)
        if cfg.lockstep:
            info.update(lockstep_timeout=cfg.lockstep_timeout, client_delay=cfg.client_delay,
                        lockstep_at_boot=cfg.lockstep_at_boot)
        self.vehicle.recompute_next()
        return info

    async def run(self) -> None:
        """Run until :meth:`stop` (or ``cfg.duration`` simulated seconds)."""
        await self.runner.run()

    def stop(self) -> None:
        self.runner.stop()

    def close(self) -> None:
        self.mavlink.close()
        if self.zenoh is not None:
            self.zenoh.close()
