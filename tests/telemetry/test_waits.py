"""offboard.telemetry.waits: waits count vehicle time from the vehicle's own stamps; local time only detects
silence (or a clock that stalls while the vehicle talks). Tested at 1x, at speedup, and with a vehicle clock that
stalls, jumps back (a reboot) or starts during the wait."""

from __future__ import annotations

import asyncio
import contextlib

from offboard.telemetry.state import VehicleClock
from offboard.telemetry.waits import STALL_FACTOR, VehicleWaits


class Local:
    """A local clock the test moves."""

    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _setup() -> tuple[VehicleClock, Local, VehicleWaits]:
    clock, local = VehicleClock(), Local()
    return clock, local, VehicleWaits(lambda: clock, local)


async def _talk(clock: VehicleClock, local: Local, waits: VehicleWaits, stamps: list[float], dt_local: float,
                until: asyncio.Task) -> int:
    """Deliver one stamped message per ``dt_local`` of local time (stamps as given) until ``until`` is done."""
    n = 0
    for v in stamps:
        if until.done():
            break
        local.t += dt_local
        clock.observe(v, local.t)
        waits.heard()
        n += 1
        for _ in range(3):  # let the waiter re-check before the next message
            await asyncio.sleep(0)
    return n


async def _run(waits: VehicleWaits, timeout: float, **kw: float) -> asyncio.Task:
    task = asyncio.ensure_future(waits.wait_for(lambda: False, timeout, **kw))
    await asyncio.sleep(0)
    return task


async def test_timeout_counts_vehicle_time_at_speedup():
    clock, local, waits = _setup()
    clock.observe(0.0, local.t)
    task = await _run(waits, 1.0)
    # vehicle at 10x: 0.01 s of vehicle time per 1 ms of local time
    n = await _talk(clock, local, waits, [0.01 * k for k in range(1, 500)], 0.001, task)
    assert await task is False
    assert n in (100, 101)  # ended by the stamp that reached 1.0 s, i.e. after 0.1 s of local time


async def test_timeout_counts_vehicle_time_at_1x_and_slower():
    for dt_local in (0.004, 0.04):  # 1x, and a vehicle 10x slower than real time (a lockstep run on a slow host)
        clock, local, waits = _setup()
        clock.observe(0.0, local.t)
        task = await _run(waits, 0.5)
        n = await _talk(clock, local, waits, [0.004 * k for k in range(1, 400)], dt_local, task)
        assert await task is False
        assert n in (125, 126)  # 0.5 s of vehicle time, whatever the local time it took


async def test_predicate_ends_the_wait_at_the_message_that_makes_it_true():
    clock, local, waits = _setup()
    clock.observe(0.0, local.t)
    task = asyncio.ensure_future(waits.wait_for(lambda: clock.latest >= 0.2, 5.0))
    await asyncio.sleep(0)
    await _talk(clock, local, waits, [0.01 * k for k in range(1, 100)], 0.01, task)
    assert await task is True
    assert abs(clock.latest - 0.2) < 1e-9


async def test_silence_ends_a_wait_in_local_time():
    clock, local, waits = _setup()
    clock.observe(0.0, local.t)
    task = await _run(waits, 10.0, silence=0.05)
    local.t += 0.06  # nothing heard for longer than the silence
    assert await asyncio.wait_for(task, 2.0) is False
    assert clock.latest == 0.0


async def test_a_clock_that_stalls_while_talking_ends_after_the_stall_factor():
    clock, local, waits = _setup()
    clock.observe(5.0, local.t)
    task = await _run(waits, 0.1, silence=1.0)
    # the vehicle keeps talking with a frozen stamp: local time runs, vehicle time does not
    n = await _talk(clock, local, waits, [5.0] * 10_000, 0.01, task)
    assert await task is False
    assert abs(n * 0.01 - (STALL_FACTOR * 0.1 + 1.0)) <= 0.02


async def test_a_clock_that_goes_back_counts_nothing_and_is_followed():
    clock, local, waits = _setup()
    clock.observe(50.0, local.t)
    task = await _run(waits, 0.5)
    stamps = [50.1, 50.2, 0.0, *(0.1 * k for k in range(1, 20))]  # a reboot after 0.2 s
    n = await _talk(clock, local, waits, stamps, 0.1, task)
    assert await task is False
    assert n == 6  # 0.2 s before the reboot + 0.3 s after it


async def test_the_clock_starting_during_the_wait_counts_the_local_time_before_it():
    clock, local, waits = _setup()
    task = await _run(waits, 1.0)
    local.t += 0.4  # 0.4 s of local time with no vehicle clock
    waits.heard()
    await asyncio.sleep(0)
    n = await _talk(clock, local, waits, [10.0 + 0.1 * k for k in range(0, 20)], 0.1, task)
    assert await task is False
    assert n == 6  # 0.5 s of local time until the first stamp starts the clock, then 0.5 s of vehicle time


async def test_sleep_and_answer():
    clock, local, waits = _setup()
    clock.observe(0.0, local.t)
    sleeper = asyncio.ensure_future(waits.sleep(0.3))
    await asyncio.sleep(0)
    await _talk(clock, local, waits, [0.1 * k for k in range(1, 10)], 0.0, sleeper)
    await sleeper
    assert abs(clock.latest - 0.3) < 1e-9
    fut: asyncio.Future[int] = asyncio.get_running_loop().create_future()
    answer = asyncio.ensure_future(waits.answer(fut, 1.0))
    await asyncio.sleep(0)
    fut.set_result(7)
    waits.heard()
    assert await answer == 7
    never: asyncio.Future[int] = asyncio.get_running_loop().create_future()
    answer = asyncio.ensure_future(waits.answer(never, 0.2))
    await asyncio.sleep(0)
    await _talk(clock, local, waits, [0.3 + 0.1 * k for k in range(1, 10)], 0.0, answer)
    assert await answer is None


async def test_waiters_are_resumed_only_at_the_message_that_ends_a_wait():
    """Conditions are checked in the receive path (heard): a message that ends no wait resumes nobody (heard
    returns 0: nothing to settle); the one that ends a wait resumes every waiter, as before at every message."""
    clock, local, waits = _setup()
    clock.observe(0.0, local.t)
    resumed: list[float] = []

    def at_02() -> bool:
        resumed.append(clock.latest)  # called by heard() at each message, and by the task when it resumes
        return clock.latest >= 0.2

    target = asyncio.ensure_future(waits.wait_for(at_02, 5.0))
    sleeper = asyncio.ensure_future(waits.sleep(10.0))
    await asyncio.sleep(0)
    counts = []
    for k in range(1, 6):
        local.t += 0.01
        clock.observe(0.1 * k, local.t)
        counts.append(waits.heard())
        await asyncio.sleep(0)
        await asyncio.sleep(0)
    assert counts == [0, 2, 0, 0, 0]  # at 0.2 s: the ending wait and the sleeper (which re-checks and waits on)
    assert await target is True
    assert resumed.count(0.2) == 2  # once in heard, once in the resumed task
    assert not sleeper.done()
    sleeper.cancel()
    with contextlib.suppress(asyncio.CancelledError):
        await sleeper
    assert waits._waiters == []  # a cancelled wait leaves nothing behind
