"""StalenessDeadline on a real event loop: a held-up loop is simulated by blocking it (time.sleep in a callback).

The machine may hold the test up as well; the assertions allow for a pause they did not make (``rec.paused``)
instead of assuming the timers run on time.
"""

from __future__ import annotations

import asyncio
import time

import pytest

from offboard.deadline import StalenessDeadline

SPAN = 0.05


class Recorder:
    def __init__(self) -> None:
        self.silent: list[tuple[float, bool]] = []
        self.held: list[float] = []
        self.paused: list[float] = []
        self.done = asyncio.Event()

    def on_silent(self, after_pause: bool) -> None:
        self.silent.append((time.monotonic(), after_pause))
        self.done.set()


def _deadline(rec: Recorder, drain=None) -> StalenessDeadline:
    return StalenessDeadline(rec.on_silent, drain=drain, on_held_up=rec.held.append, on_pause=rec.paused.append)


async def test_a_silent_source_is_declared_silent_after_one_span() -> None:
    rec = Recorder()
    d = _deadline(rec)
    t0 = time.monotonic()
    d.arm(SPAN)
    assert d.armed and d.span == SPAN
    await asyncio.wait_for(rec.done.wait(), 2.0)
    assert len(rec.silent) == 1 and rec.silent[0][1] is bool(rec.paused)  # False unless the machine paused us
    assert rec.silent[0][0] - t0 >= SPAN * 0.99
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


async def test_a_backlog_found_at_the_deadline_rearms_it() -> None:
    """The app held up while the samples kept coming: the drain finds one and nothing fails."""
    rec = Recorder()
    d: StalenessDeadline

    def drain() -> int:
        d.arm(SPAN)  # the drain's handler saw a sample of the source
        return 5

    d = _deadline(rec, drain)
    d.arm(SPAN)
    time.sleep(3 * SPAN)  # the loop is held up past the deadline
    await asyncio.sleep(SPAN * 0.5)
    assert rec.silent == [] and d.armed
    assert rec.held and rec.held[0] >= 3 * SPAN * 1e3 * 0.99 and rec.paused == []
    d.cancel()


async def test_a_late_deadline_with_no_backlog_waits_one_more_span_once() -> None:
    """The whole machine paused (nothing waits): one more span of running time, then silent, said so."""
    rec = Recorder()
    d = _deadline(rec, lambda: 0)
    d.arm(SPAN)
    time.sleep(3 * SPAN)
    t_resume = time.monotonic()
    await asyncio.wait_for(rec.done.wait(), 2.0)
    assert len(rec.paused) == 1 and rec.paused[0] >= 1.9 * SPAN
    assert len(rec.held) == 1 and rec.held[0] == pytest.approx(rec.paused[0] * 1e3)
    (t_silent, after_pause), = rec.silent
    assert after_pause is True
    assert t_silent - t_resume >= SPAN * 0.99  # the extra span is counted from the resume


async def test_a_sample_after_the_pause_ends_the_grace() -> None:
    rec = Recorder()
    d = _deadline(rec, lambda: 0)
    d.arm(SPAN)
    time.sleep(3 * SPAN)
    await asyncio.sleep(0.01)  # the late deadline ran: grace
    assert len(rec.paused) == 1 and rec.silent == []
    d.arm(SPAN)  # the vehicle's sample arrives: normal again
    await asyncio.wait_for(rec.done.wait(), 2.0)
    assert rec.silent[0][1] is (len(rec.paused) > 1)  # this silence is the link's (unless the machine paused us)


async def test_a_second_late_deadline_in_a_row_fails_safe() -> None:
    """A grace is given once: a pause during the extra span does not buy another."""
    rec = Recorder()
    d = _deadline(rec, lambda: 0)
    d.arm(SPAN)
    time.sleep(3 * SPAN)
    await asyncio.sleep(0.01)
    assert len(rec.paused) == 1
    time.sleep(3 * SPAN)
    await asyncio.wait_for(rec.done.wait(), 2.0)
    assert len(rec.paused) == 1 and rec.silent[0][1] is True


async def test_a_drain_that_ends_the_flight_is_not_a_pause() -> None:
    rec = Recorder()
    d: StalenessDeadline

    def drain() -> int:
        d.cancel()  # a handler in the backlog ended the flight (failsafe, yield, disarm)
        return 1

    d = _deadline(rec, drain)
    d.arm(SPAN)
    time.sleep(2 * SPAN)
    await asyncio.sleep(0.01)
    assert rec.silent == [] and rec.held == [] and not d.armed


def test_bad_fraction_is_refused() -> None:
    with pytest.raises(ValueError, match="held_up_fraction"):
        StalenessDeadline(lambda p: None, held_up_fraction=0.0)
