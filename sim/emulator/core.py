"""The plant and autopilot core that every link side drives: :class:`Plant` (rigid body, rotors, ground, contact,
scripted loads) and :class:`Vehicle` (the plant, the autopilot personality, its sensors and estimate, the
simulated clock, one physics step, and the simulated-time event queue).

A *link side* (the MAVLink side, :mod:`sim.emulator.mavlink`; PX4's Zenoh side, :mod:`sim.emulator.zenoh`) is
anything with the :class:`LinkSide` methods: the vehicle asks it, at each event, to emit what is due, and when
its next emission is due. The core imports no side.
"""

from __future__ import annotations

import heapq
import math
import random
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

from offboard.config.airframe import Airframe, load_airframe
from offboard.config.paths import config_dir
from sim.autopilot.ardupilot import ArduCopter
from sim.autopilot.core import Autopilot, BootProfile, Estimate
from sim.autopilot.px4 import PX4
from sim.contact import ToolContact
from sim.emulator.config import EmulatorConfig
from sim.emulator.defs import BOOT_PROFILES, HOMES, Counters
from sim.emulator.world import ToolLoad, World, load_world
from sim.ground import Ground
from sim.rigid_body import BodyState, RigidBody, RigidBodyParams
from sim.rotors import QuadRotors
from sim.sensors import Estimator, ForceTorqueSensor, RealisticEstimator, load_real_world
from sim.wrenches import angular_damping, sum_wrenches, wrenches_from_tables

__all__ = ["LinkSide", "Plant", "Vehicle"]


class LinkSide(Protocol):
    """What the vehicle asks of a link side at each event (see the module docstring)."""

    def emit_due(self, t: float) -> float | None:
        """Send everything due at simulated time ``t`` [s]; returns :meth:`next_due` after it if the side knows it
        without another look (None: the vehicle asks :meth:`next_due`)."""

    def next_due(self) -> float:
        """Simulated time [s] of the side's next emission (``inf``: none)."""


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
                   sum_wrenches(ground, contact, scripted, tool_load, angular_damping(airframe.angular_damping)))


class Vehicle:
    """The emulated vehicle: plant, autopilot (``ap``), sensors (``estimator``, ``ft``), estimate (``est``, and
    ``est_reported`` the realistic world's latency behind it), the simulated clock (``t`` [s], step ``k``), the
    event queue (:meth:`schedule`) and the link sides it serves (``sides``).

    Parameters
    ----------
    cfg : EmulatorConfig
    airframe : Airframe, optional
        Overrides ``cfg.vehicle``.
    world : World, optional
        Overrides ``cfg.world``.

    Raises
    ------
    ValueError, ParameterError
        A bad vehicle or world file, boot stage or parameter (the message names it).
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
        yaw_rate = rw_file.px4_yaw_rate if rw_file is not None else None
        if cfg.autopilot == "px4":
            self.ap: Autopilot = PX4(self.airframe, boot, self.dt, self.n_ctrl, version=cfg.px4_version,
                                     rate_loop=rate_loop, yaw_rate=yaw_rate)
        elif yaw_rate is not None:
            raise ValueError(f"the realistic world {rw_file.name!r} sets [rate_loop] px4_yaw_rate, PX4's rate "
                             "controller: give it to the PX4 personality, not ArduPilot")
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
        if rw_file is not None and not cfg.legacy_sensors:
            self.estimator: Estimator | RealisticEstimator = RealisticEstimator(rw_file, random.Random(cfg.seed + 1))
        else:
            self.estimator = Estimator(cfg.sensors, random.Random(cfg.seed + 1))
        self.ft = ForceTorqueSensor(cfg.sensors.ft_noise, random.Random(cfg.seed + 2))
        self.t = 0.0
        self.k = 0
        self.est = Estimate(start.position, start.velocity, start.quaternion, start.rates)
        self.est_reported = self.est  # what the links report (the realistic world's latency behind ``est``)
        self._v_prev = start.velocity
        self.accel_world = (0.0, 0.0, 0.0)
        self.commands = [0.0, 0.0, 0.0, 0.0]
        self.counters = Counters()
        self.sides: list[LinkSide] = []
        self._queue: list[tuple[float, int, Callable[[], None]]] = []
        self._qseq = 0
        self._next_event = 0.0

    # ------------------------------------------------------------------ the plant's parts, by their usual names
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

    # ------------------------------------------------------------------ stepping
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
            estimator = self.estimator
            self.est = est = estimator.update(self.t, pos, vel, q, w)
            self.est_reported = estimator.reported or est
            cmds = self.ap.control(self.t, est, self.ground.in_contact(pos))
            for u in cmds:  # last guard before the motors: zero thrust, counted
                if not math.isfinite(u):
                    self.counters.nonfinite_motor_commands += 1
                    cmds = [0.0] * len(cmds)
                    break
            self.commands = cmds
        rotors = self.rotors
        rotors.step(self.dt, self.commands)
        rho, tau = rotors.wrench()
        body.step(self.dt, rho, tau, self.plant.wrench)
        self.t = t = body.time
        if t >= self._next_event or self.ap.texts:
            self._events()

    def _events(self) -> None:
        t = self.t
        q = self._queue
        while q and q[0][0] <= t:
            _, _, fn = heapq.heappop(q)
            fn()
        nxt = math.inf
        for side in self.sides:
            due = side.emit_due(t)
            if due is None:
                due = side.next_due()
            if due < nxt:
                nxt = due
        if q and q[0][0] < nxt:  # what the sides scheduled too (a frame a fault delays)
            nxt = q[0][0]
        if self.ap.texts:
            nxt = t
        self._next_event = nxt

    def recompute_next(self) -> None:
        """Recompute when the next event is due (after a side changed its streams, or the autopilot has text)."""
        nxt = self._queue[0][0] if self._queue else math.inf
        for side in self.sides:
            due = side.next_due()
            if due < nxt:
                nxt = due
        if self.ap.texts:
            nxt = self.t
        self._next_event = nxt

    def schedule(self, t: float, fn: Callable[[], None]) -> None:
        """Run ``fn`` at simulated time ``t`` [s] (fault delays, a client's compute time)."""
        self._qseq += 1
        heapq.heappush(self._queue, (t, self._qseq, fn))
        if t < self._next_event:
            self._next_event = t
