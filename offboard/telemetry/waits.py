"""Waiting on the vehicle's clock: every timer of a task or tool counts vehicle time from the vehicle's own
stamps, so a run's sequence of commands depends on the vehicle's messages alone; local time only detects a
vehicle that has gone silent.

:class:`VehicleWaits` is shared by every backend: the receive path calls :meth:`VehicleWaits.heard` for each
message (it wakes the waiters), the protocol and the supervisor :meth:`~VehicleWaits.wait_for` and
:meth:`~VehicleWaits.sleep`.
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


def _wake(fut: asyncio.Future[None]) -> None:
    if not fut.done():
        fut.set_result(None)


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
        v, now_l = w.now(), w._local()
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
        self._waiters: list[asyncio.Future[None]] = []
        self.last_heard = -math.inf  # local time [s] of the newest message

    def heard(self) -> int:
        """A message arrived: wake every waiter to re-check its condition; returns how many waiters there were
        (woken now, or woken by their local timer and not yet resumed: either resumes next and sees this
        message)."""
        self.last_heard = self._local()
        waiters, self._waiters = self._waiters, []
        for w in waiters:
            if not w.done():
                w.set_result(None)
        return len(waiters)

    async def _woken(self, loop: asyncio.AbstractEventLoop, local_s: float) -> None:
        """Until the next message (:meth:`heard`) or ``local_s`` [s] of local time, whichever is first.

        The waiting task resumes in the event-loop iteration right after the message's callback (one hop: the
        future's result wakes the task directly, not through ``asyncio.wait_for``'s inner task), so what it sends
        in answer leaves before the link hands over its next message (:meth:`woke` and the backends' settling)."""
        fut: asyncio.Future[None] = loop.create_future()
        self._waiters.append(fut)
        timer = loop.call_later(local_s, _wake, fut)
        try:
            await fut
        finally:
            timer.cancel()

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
        while not predicate():
            if dl.expired:
                return False
            await self._woken(loop, max(min(dl.remaining / self._vehicle()[1], silence), 1e-3))
        return True

    async def sleep(self, seconds: float, silence: float = SILENCE_S) -> None:
        """``seconds`` of vehicle time (or ``silence`` [s] of local time without a message)."""
        await self.wait_for(_never, seconds, silence)

    async def wait_local(self, predicate: Callable[[], bool], timeout: float) -> bool:
        """Until ``predicate()`` or ``timeout`` [s] of local time: before there is a vehicle clock to count."""
        deadline = self._local() + timeout
        loop = asyncio.get_running_loop()
        while not predicate():
            remaining = deadline - self._local()
            if remaining <= 0.0:
                return False
            await self._woken(loop, remaining)
        return True

    async def answer(self, fut: asyncio.Future[Any], timeout: float) -> Any:
        """The result of ``fut`` once it is set within ``timeout`` [s] of vehicle time, else None."""
        await self.wait_for(fut.done, timeout)
        return fut.result() if fut.done() and not fut.cancelled() else None
