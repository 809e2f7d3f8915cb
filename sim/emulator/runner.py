"""The emulator's run loop: each wake-up of the event loop reads the link sides, asks the
:class:`~sim.scheduler.Scheduler` how far simulated time may go (real time, speedup, ``max``, lockstep), steps
the :class:`~sim.emulator.core.Vehicle` and plans the next wake-up.

It also keeps what lockstep needs of every side alike: a client's input *held* (anything with ``hold()`` and
``release()``, :class:`Holdable`) from its answer to the next wait, :meth:`Runner.wake` when an answer ends a wait
outside a wake-up, and the ``--lockstep-at-boot`` hold, whose client-side questions (is the client streaming, may
simulated time step once for a first heartbeat) it asks a :class:`BootGate` (the MAVLink side's API link)."""

from __future__ import annotations

import asyncio
import sys
import time
from typing import Protocol

from sim.emulator.core import Vehicle
from sim.scheduler import Scheduler

__all__ = ["BOOT_HOLD_S", "BootGate", "Drainable", "Holdable", "Runner"]

_MAX_CHUNK_S = 0.02  # s of simulated time advanced between two looks at the links
BOOT_HOLD_S = 30.0  # s of wall time --lockstep-at-boot holds simulated time for a client at most
_BOOT_POLL_S = 0.02  # s of wall time between two looks at a boot hold (a client's message ends it at once)


class Holdable(Protocol):
    """An input that can be held: what arrives from :meth:`hold` on is handed over at :meth:`release`."""

    def hold(self) -> None: ...

    def release(self) -> None: ...


class Drainable(Protocol):
    """A link side whose waiting input can be handed over at once."""

    def drain(self) -> None:
        """Hand every input already waiting to its handler (before stepping)."""


class BootGate(Drainable, Protocol):
    """The client-side questions of the ``--lockstep-at-boot`` hold (see :meth:`Runner._boot_holds`)."""

    def client_streaming(self, heard: bool) -> bool:
        """True once the hold may end: no client link at all, or the client was ``heard`` and asked for the
        samples lockstep answers (ATTITUDE)."""

    def speaks_first(self) -> bool:
        """True when the vehicle speaks first on the client link (``udpout``): one chunk is stepped for its first
        heartbeat, so that a listening client knows where to speak."""


class Runner:
    """Runs ``vehicle`` under ``scheduler`` on the running event loop until :meth:`stop`.

    Parameters
    ----------
    vehicle : Vehicle
    scheduler : Scheduler

    The side that carries the client is attached after (:meth:`attach`): it is built with the runner.
    """

    def __init__(self, vehicle: Vehicle, scheduler: Scheduler) -> None:
        self.vehicle = vehicle
        self.scheduler = scheduler
        self.gate: BootGate | None = None
        self.drains: list[Drainable] = []  # sides whose waiting input is handed over before each step
        cfg = vehicle.cfg
        self._loop: asyncio.AbstractEventLoop | None = None
        self._done: asyncio.Future | None = None
        self._handle: asyncio.Handle | None = None
        self._in_tick = False
        self._boot_hold = cfg.lockstep_at_boot  # simulated time waits for the client (see _boot_holds)
        self._hold_to_first_wait = cfg.lockstep_at_boot  # the client's messages act at the first wait (client_heard)
        self._client_heard = False
        self._held: list[Holdable] = []
        self.also_hold: list[Holdable] = []  # the client's other inputs, held with any one (two transports)
        self.wall_start = 0.0
        self.cpu_start = 0.0

    def attach(self, side: Drainable, gate: bool = False) -> None:
        """Drain ``side``'s waiting input before each step; with ``gate`` it is the :class:`BootGate` too."""
        self.drains.append(side)
        if gate:
            self.gate = side  # type: ignore[assignment]

    # ------------------------------------------------------------------ running
    async def run(self) -> None:
        """Run until :meth:`stop` (or ``cfg.duration`` simulated seconds)."""
        self._loop = asyncio.get_running_loop()
        self._done = self._loop.create_future()
        self.scheduler.start(self.vehicle.t, self._loop.time())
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
        for side in self.drains:
            side.drain()
        sched = self.scheduler
        vehicle = self.vehicle
        now_w = loop.time()
        if self._boot_hold and self._boot_holds(now_w):
            self._handle = loop.call_at(now_w + _BOOT_POLL_S, self._tick)
            return
        if sched.blocked and sched.check_timeout(vehicle.t, now_w):
            self._hold_to_first_wait = False
            self._release_input()
        if not sched.engaged:
            self._release_input()
        # --lockstep-at-boot, from the client's first message to the first wait (PX4: its telemetry starts 0.2 s
        # after boot): as fast as possible, so the client's first commands meet their answers before any timeout
        # of its own that counts local time (there is no vehicle clock before the first stamped message)
        target = vehicle.t + _MAX_CHUNK_S if self._hold_to_first_wait else sched.target(vehicle.t, now_w, _MAX_CHUNK_S)
        # Advance at most one chunk of simulated time before letting the loop read the links again: a catch-up
        # after a stall must not run past a setpoint or command that is already waiting in a socket.
        end = min(target, vehicle.t + _MAX_CHUNK_S)
        duration = vehicle.cfg.duration
        try:
            while not sched.blocked and vehicle.t + 0.5 * vehicle.dt <= end:
                vehicle.step()
                if duration is not None and vehicle.t >= duration:
                    self.stop()
                    return
        except Exception as exc:  # never die silently inside a callback
            print(f"emulator: internal error at t = {vehicle.t:.3f} s: {exc!r}", file=sys.stderr)
            if self._done is not None and not self._done.done():
                self._done.set_exception(exc)
            return
        if sched.blocked:  # lockstep: wait for the stamped setpoint (it wakes us) or the timeout
            sched.begin_wait(loop.time())
            self._hold_to_first_wait = False
            self._release_input()  # what came after the last answer acts now, at this wait's simulated time
        if sched.blocked:
            self._handle = loop.call_at(sched.deadline, self._tick)
        elif sched.unpaced or self._hold_to_first_wait or vehicle.t + 0.5 * vehicle.dt <= target:
            self._handle = loop.call_soon(self._tick)  # more to do: after the pending I/O
        else:
            self._handle = loop.call_at(now_w + vehicle.cfg.tick_s, self._tick)

    # ------------------------------------------------------------------ lockstep at boot
    def _boot_holds(self, now_w: float) -> bool:
        """``--lockstep-at-boot``: True while simulated time waits for the client, so that a client answering every
        ATTITUDE (the app's ``--lockstep``) meets the same vehicle at the same simulated time in every run.

        Simulated time holds until the client's first message on the API link (a ``udpout`` API link first steps one
        chunk, so its first HEARTBEAT tells a listening client where to speak); then, where the autopilot streams
        no ATTITUDE until asked (ArduPilot), after the first step (its first HEARTBEAT) until the client asks for
        ATTITUDE. At most :data:`BOOT_HOLD_S` of wall time (counted ``lockstep_boot_timeouts``, then free-run)."""
        gate = self.gate
        assert gate is not None, "a boot hold needs the client's side attached (Runner.attach(side, gate=True))"
        if gate.client_streaming(self._client_heard):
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
            self.scheduler.start(self.vehicle.t, now_w)  # the pacing starts with the client
            return False
        if self.vehicle.k == 0 and (self._client_heard or gate.speaks_first()):
            return False  # one chunk, for the first HEARTBEAT (udpout: to the fixed address, so the client can speak)
        # simulated time stands still: what the client asks is handled at once, one message at a time (the API link
        # holds again after each, client_heard), and no further once ATTITUDE is asked for: what comes after that
        # acts at the first wait. Else whether the client's next request (sent on the answer to the ATTITUDE one)
        # was still handled here or at the first wait would depend on when its datagram came (ArduPilot's stream
        # requests: two lockstep flights differed from t = 0.203 s on)
        while self._held and not gate.client_streaming(self._client_heard):
            self._held.pop(0).release()
        return True

    @property
    def boot_holding(self) -> bool:
        """True while ``--lockstep-at-boot`` holds simulated time for the client (see :meth:`_boot_holds`)."""
        return self._boot_hold

    def client_heard(self, source: Holdable) -> None:
        """A message from the client on ``source``: it ends a boot hold at once. With ``--lockstep-at-boot`` what
        the client sends next, until the first lockstep wait, acts at that wait (or, while simulated time stands
        still for an ATTITUDE stream to be asked for, at the next wake-up): not at whatever simulated time the
        emulator happened to reach meanwhile (PX4's telemetry starts 0.2 s after boot)."""
        self._client_heard = True
        if self._hold_to_first_wait:
            self.hold_input(source)
        if self._boot_hold:
            self.wake()

    def client_refused(self) -> None:
        """Frames from the client that signing refused: a boot hold ends (free-running, as a real autopilot
        streams to whoever it cannot trust), since that client's answers would never count."""
        if self._boot_hold:
            print("emulator: --lockstep-at-boot: the API client's frames fail signing; free-running",
                  file=sys.stderr)
            self._boot_hold = False
            self._hold_to_first_wait = False
            self._release_input()
            self.scheduler.start(self.vehicle.t, self.wall_time())
            self.wake()

    # ------------------------------------------------------------------ held input
    def hold_input(self, source: Holdable) -> None:
        """Keep what ``source`` (and :attr:`also_hold`) receives from now on until the next lockstep wait
        (:meth:`_release_input`)."""
        for src in (source, *self.also_hold):
            if src not in self._held:
                src.hold()
                self._held.append(src)

    def _release_input(self) -> None:
        """Hand over, at the current simulated time, what the held inputs received since the client's answer."""
        while self._held:
            self._held.pop(0).release()

    def wall_time(self) -> float:
        """Wall (event-loop) time [s]; read only for pacing and the lockstep timeout."""
        return self._loop.time() if self._loop is not None else time.monotonic()

    def wake(self) -> None:
        """A lockstep wait (or a boot hold) ended outside :meth:`_tick` (an input callback): step again at once."""
        if self._in_tick or self._loop is None or self._done is None or self._done.done():
            return
        if self._handle is not None:
            self._handle.cancel()
        self._handle = self._loop.call_soon(self._tick)
