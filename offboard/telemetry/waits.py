"""Waiting on the vehicle's clock: every timer of a task or tool counts vehicle time from the vehicle's own
stamps, so a run's sequence of commands depends on the vehicle's messages alone; local time only detects a
vehicle that has gone silent.

:class:`VehicleWaits` is shared by every backend: the receive path calls :meth:`VehicleWaits.heard` for each
message, the protocol and the supervisor :meth:`~VehicleWaits.wait_for` and :meth:`~VehicleWaits.sleep`.

Each wait's condition (its predicate, or its :class:`VehicleDeadline` having expired) is checked *in the receive
path*, at every message, by :meth:`VehicleWaits.heard`; the waiting task is resumed only when one holds. When one
does, every waiter is resumed, as it was at every message when each waiter re-checked its own condition in its own
task (22 k task resumes, futures and timers in a 15 s hover at 250 Hz, for the two or three waits of a flight), so
a message that ends one wait reaches the others exactly as before, and what is sent in answer is still a function
of the messages received alone (the backends settle after a message that resumed a waiter). A wait's local timer
(silence, a stalled clock, a condition set by something other than a message) is checked where it falls, without
resuming the task unless the condition holds.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable
from typing import Any

from offboard.telemetry.state import VehicleClock

__all__ = ["SILENCE_S", "STALL_FACTOR", "VehicleDeadline", "VehicleWaits"]

SILENCE_S = 3.0  # local time [s] without any message after which a wait on the vehicle clock gives up
STALL_FACTOR = 20.0  # a wait also ends after this many times its span of local time (a stalled vehicle clock)


def _never() -> bool:
    return False


class _Waiter:
    """One waiting task: its condition, the future it awaits, and its local timer."""

    __slots__ = ("fut", "ready", "timer")

    def __init__(self, fut: asyncio.Future[None], ready: Callable[[], bool]) -> None:
        self.fut = fut
        self.ready = ready
        self.timer: asyncio.TimerHandle | None = None

    def holds(self) -> bool:
        """The condition (an error in it counts as holding: the waiting task then meets it in its own context)."""
        try:
            return bool(self.ready())
        except Exception:
            return True

    def wake(self) -> None:
        if not self.fut.done():
            self.fut.set_result(None)


class VehicleDeadline:
    """A span of vehicle time from the moment it is made (see the module docstring).

    It has expired once ``timeout`` [s] of vehicle time has passed, or nothing was heard for ``silence`` [s] of
    local time, or — a vehicle whose clock stalls while it talks — :data:`STALL_FACTOR` × ``timeout`` +
    ``silence`` of local time has passed. Vehicle time is summed from the stamps' forward steps, so a clock that
    goes back (a reboot) counts nothing and is followed from its new value; before the vehicle clock exists local
    time counts. Every loop that retries until a deadline uses one, so a silent vehicle ends it too.
    """

    def __init__(self, waits: VehicleWaits, timeout: float, silence: float = SILENCE_S) -> None:
        self._waits = waits
        self.timeout = float(timeout)
        self.silence = float(silence)
        self._l0 = waits._local()
        self._v_last = waits.now()
        self._elapsed = 0.0

    def _update(self) -> float:
        w = self._waits
        c = w._clock()  # w.now() read in place: this runs for every waiter at every message (VehicleWaits.heard)
        v, now_l = (c.latest if c is not None else math.nan), w._local()
        if math.isnan(v) or math.isnan(self._v_last):  # no vehicle clock (yet): local time counts
            self._elapsed = now_l - self._l0
        elif v > self._v_last:
            self._elapsed += v - self._v_last
        self._v_last = v
        return now_l

    @property
    def elapsed(self) -> float:
        """Vehicle time [s] counted so far."""
        self._update()
        return self._elapsed

    @property
    def remaining(self) -> float:
        """Vehicle time [s] left (≥ 0)."""
        return max(0.0, self.timeout - self.elapsed)

    @property
    def expired(self) -> bool:
        now_l = self._update()
        return (self._elapsed >= self.timeout or now_l - max(self._waits.last_heard, self._l0) > self.silence
                or now_l - self._l0 > STALL_FACTOR * self.timeout + self.silence)


class VehicleWaits:
    """Waits on the vehicle clock (see the module docstring).

    Parameters
    ----------
    clock : callable
        Returns the :class:`VehicleClock` in use (it may be created after this object).
    local_clock : callable
        Local monotonic clock [s].
    """

    def __init__(self, clock: Callable[[], VehicleClock | None], local_clock: Callable[[], float]) -> None:
        self._clock = clock
        self._local = local_clock
        self._waiters: list[_Waiter] = []
        self.last_heard = -math.inf  # local time [s] of the newest message

    def heard(self) -> int:
        """A message arrived: check every waiter's condition now; when one holds, resume every waiter (each
        re-checks its own in its task, as at every message before). Returns how many waiters resume after this
        message: all of them when one held, else those already woken by their local timer and not yet resumed
        (either kind resumes next and sees this message); 0 when nothing will run in answer to it."""
        self.last_heard = self._local()
        waiters = self._waiters
        if not waiters:
            return 0
        pending = 0
        hit = False
        for w in waiters:
            if w.fut.done():
                pending += 1
            elif w.holds():
                hit = True
                break
        if not hit:
            return pending
        self._waiters = []
        for w in waiters:
            w.wake()
        return len(waiters)

    def _local_timer(self, w: _Waiter, local_s: Callable[[], float]) -> None:
        """A waiter's local timer fell due: resume it if its condition holds, else wait ``local_s()`` [s] more."""
        w.timer = None
        if w.fut.done():
            return
        if w.holds():
            w.wake()
            return
        w.timer = asyncio.get_running_loop().call_later(local_s(), self._local_timer, w, local_s)

    async def _until(self, loop: asyncio.AbstractEventLoop, ready: Callable[[], bool],
                     local_s: Callable[[], float]) -> None:
        """Until ``ready()`` holds at a message (:meth:`heard`) or at the local timer, which falls ``local_s()`` [s]
        of local time from now and again from each fall at which ``ready()`` does not hold.

        The waiting task resumes in the event-loop iteration right after the message's callback (one hop: the
        future's result wakes the task directly), so what it sends in answer leaves before the link hands over
        its next message (the backends' settling)."""
        w = _Waiter(loop.create_future(), ready)
        self._waiters.append(w)
        w.timer = loop.call_later(local_s(), self._local_timer, w, local_s)
        try:
            await w.fut
        finally:
            if w.timer is not None:
                w.timer.cancel()
                w.timer = None
            if w in self._waiters:
                self._waiters.remove(w)

    def _vehicle(self) -> tuple[float, float]:
        c = self._clock()
        return (c.latest, max(c.rate, 1e-3)) if c is not None else (math.nan, 1.0)

    def now(self) -> float:
        """Vehicle time [s] of the newest stamped message (``nan`` before the first); never extrapolated."""
        return self._vehicle()[0]

    def deadline(self, timeout: float, silence: float = SILENCE_S) -> VehicleDeadline:
        """A deadline ``timeout`` [s] of vehicle time from now (see :class:`VehicleDeadline`)."""
        return VehicleDeadline(self, timeout, silence)

    async def wait_for(self, predicate: Callable[[], bool], timeout: float, silence: float = SILENCE_S) -> bool:
        """Until ``predicate()`` holds (re-checked at every message): True; False once the
        :class:`VehicleDeadline` of ``timeout`` [s] has expired."""
        loop = asyncio.get_running_loop()
        dl = self.deadline(timeout, silence)

        def ready() -> bool:
            return predicate() or dl.expired

        def local_s() -> float:
            return max(min(dl.remaining / self._vehicle()[1], silence), 1e-3)

        while not predicate():
            if dl.expired:
                return False
            await self._until(loop, ready, local_s)
        return True

    async def sleep(self, seconds: float, silence: float = SILENCE_S) -> None:
        """``seconds`` of vehicle time (or ``silence`` [s] of local time without a message)."""
        await self.wait_for(_never, seconds, silence)

    async def wait_local(self, predicate: Callable[[], bool], timeout: float) -> bool:
        """Until ``predicate()`` or ``timeout`` [s] of local time: before there is a vehicle clock to count."""
        deadline = self._local() + timeout
        loop = asyncio.get_running_loop()

        def ready() -> bool:
            return predicate() or self._local() >= deadline

        def local_s() -> float:
            return max(deadline - self._local(), 1e-3)

        while not predicate():
            if deadline - self._local() <= 0.0:
                return False
            await self._until(loop, ready, local_s)
        return True

    async def answer(self, fut: asyncio.Future[Any], timeout: float) -> Any:
        """The result of ``fut`` once it is set within ``timeout`` [s] of vehicle time, else None."""
        await self.wait_for(fut.done, timeout)
        return fut.result() if fut.done() and not fut.cancelled() else None
