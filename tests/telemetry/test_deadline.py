"""StalenessDeadline on a real event loop; the app being held up is simulated by blocking the loop (time.sleep).

The machine may hold the test up as well; the assertions allow for pauses they did not make instead of assuming
that the timers run on time, and bound times from below (a silence is never declared early).
"""

from __future__ import annotations

import asyncio
import time

import pytest

from offboard.telemetry.deadline import CHECKS_PER_SPAN, StalenessDeadline

SPAN = 0.05
STEP = SPAN / CHECKS_PER_SPAN


class Recorder:
    def __init__(self) -> None:
        self.silent: list[tuple[float, bool]] = []
        self.held: list[float] = []
        self.paused: list[float] = []
        self.done = asyncio.Event()

    def on_silent(self, after_pause: bool) -> None:
        self.silent.append((time.monotonic(), after_pause))
        self.done.set()


def _deadline(rec: Recorder, drain=None, **kw) -> StalenessDeadline:
    return StalenessDeadline(rec.on_silent, drain=drain, on_held_up=rec.held.append, on_pause=rec.paused.append,
                             **kw)


async def test_a_silent_source_is_declared_silent_after_one_span() -> None:
    rec = Recorder()
    d = _deadline(rec)
    t0 = time.monotonic()
    d.arm(SPAN)
    assert d.armed and d.span == SPAN
    await asyncio.wait_for(rec.done.wait(), 2.0)
    (t_silent, after_pause), = rec.silent
    assert after_pause is bool(rec.held)  # False unless the machine held this test up
    assert t_silent - t0 >= SPAN * 0.99
    assert not d.armed


async def test_samples_rearm_it_and_cancel_stops_it() -> None:
    rec = Recorder()
    d = _deadline(rec)
    for _ in range(10):  # a sample every 0.4 span for 4 spans
        d.arm(SPAN)
        await asyncio.sleep(0.4 * SPAN)
    d.cancel()
    assert not d.armed
    await asyncio.sleep(2 * SPAN)
    assert rec.silent == []


async def test_a_backlog_found_after_a_pause_rearms_it() -> None:
    """The app held up while the samples kept coming: the drain finds one and nothing fails."""
    rec = Recorder()
    d: StalenessDeadline

    def drain() -> int:
        d.arm(SPAN)  # the drain's handler saw a sample of the source
        return 5

    d = _deadline(rec, drain)
    d.arm(SPAN)
    time.sleep(3 * SPAN)  # the loop is held up past the deadline
    await asyncio.sleep(STEP * 0.5)
    assert rec.silent == [] and d.armed
    assert rec.held and rec.held[0] >= (3 * SPAN - 2 * STEP) * 1e3
    assert rec.paused == []  # a backlog was found: nothing to say
    d.cancel()


async def test_a_pause_of_the_machine_is_not_counted_as_silence() -> None:
    """Nothing waits after the pause (the vehicle was paused too): one span of running time, then silent."""
    rec = Recorder()
    d = _deadline(rec, lambda: 0)
    d.arm(SPAN)
    time.sleep(3 * SPAN)
    t_resume = time.monotonic()
    await asyncio.wait_for(rec.done.wait(), 2.0)
    assert len(rec.paused) == 1 and rec.paused[0] >= 3 * SPAN - 2 * STEP
    (t_silent, after_pause), = rec.silent
    assert after_pause is True
    assert t_silent - t_resume >= SPAN - 2 * STEP  # at most one check period before the pause was counted


async def test_a_pause_that_ends_before_the_deadline_is_not_counted_either() -> None:
    """The pause falls inside the span and ends before it: the deadline runs on time, yet the app was away."""
    rec = Recorder()
    d = _deadline(rec, lambda: 0)
    t0 = time.monotonic()
    d.arm(SPAN)
    await asyncio.sleep(0.1 * SPAN)
    loop = asyncio.get_running_loop()
    loop.call_soon(time.sleep, 0.7 * SPAN)  # held up from 0.1 to 0.8 span
    await asyncio.wait_for(rec.done.wait(), 2.0)
    (t_silent, after_pause), = rec.silent
    assert after_pause is True and rec.paused
    assert t_silent - t0 >= SPAN + 0.7 * SPAN - 2 * STEP


async def test_pauses_add_at_most_max_pause() -> None:
    """The app held up again and again while the vehicle is silent: declared silent within span + max_pause."""
    rec = Recorder()
    d = _deadline(rec, lambda: 0, max_pause=0.2)
    loop = asyncio.get_running_loop()
    stop = False

    def hold() -> None:  # 2 steps running, then held up for 5 steps, over and over
        time.sleep(5 * STEP)
        if not stop:
            loop.call_later(2 * STEP, hold)

    t0 = time.monotonic()
    d.arm(SPAN)
    loop.call_later(STEP * 0.5, hold)
    try:
        await asyncio.wait_for(rec.done.wait(), 3.0)
    finally:
        stop = True
    (t_silent, after_pause), = rec.silent
    assert after_pause is True
    assert SPAN <= t_silent - t0 <= SPAN + 0.2 + 6 * STEP  # the bound, plus one hold that straddles it


async def test_a_sample_after_the_pause_starts_afresh() -> None:
    rec = Recorder()
    d = _deadline(rec, lambda: 0)
    d.arm(SPAN)
    time.sleep(3 * SPAN)
    await asyncio.sleep(STEP)  # the pause was found
    assert len(rec.paused) == 1 and rec.silent == []
    n_held = len(rec.held)
    d.arm(SPAN)  # the vehicle's sample arrives: normal again
    await asyncio.wait_for(rec.done.wait(), 2.0)
    assert rec.silent[0][1] is (len(rec.held) > n_held)  # this silence is the link's (unless the machine paused us)


async def test_a_drain_that_ends_the_flight_is_not_a_pause() -> None:
    rec = Recorder()
    d: StalenessDeadline

    def drain() -> int:
        d.cancel()  # a handler in the backlog ended the flight (failsafe, yield, disarm)
        return 1

    d = _deadline(rec, drain)
    d.arm(SPAN)
    time.sleep(2 * SPAN)
    await asyncio.sleep(STEP)
    assert rec.silent == [] and rec.paused == [] and not d.armed


def test_bad_max_pause_is_refused() -> None:
    with pytest.raises(ValueError, match="max_pause"):
        StalenessDeadline(lambda p: None, max_pause=0.0)


async def test_samples_rearm_it_without_a_timer_each() -> None:
    """A sample moves the deadline, not the loop's timers: one pending timer however many samples (it used to be
    one cancelled handle left in the loop's heap per sample); the silence is still judged from the last one."""
    rec = Recorder()
    d = _deadline(rec)
    loop = asyncio.get_running_loop()
    before = len(loop._scheduled)  # type: ignore[attr-defined]
    for _ in range(1000):
        d.arm(SPAN)
    assert len(loop._scheduled) - before == 1  # type: ignore[attr-defined]
    t_last = time.monotonic()
    for _ in range(5):  # samples every 0.6 check period: the timer falls before the check is due and moves
        await asyncio.sleep(0.6 * STEP)
        d.arm(SPAN)
        t_last = time.monotonic()
    await asyncio.wait_for(rec.done.wait(), 2.0)
    (t_silent, _), = rec.silent
    assert t_silent - t_last >= SPAN * 0.99
