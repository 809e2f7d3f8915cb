"""The staleness deadline of a telemetry source that drives the loop (ATTITUDE): a timer re-armed at every sample.

When it runs out, the source has been silent for its limit while the app was listening: the app stops
commanding (the link is lost, or the vehicle stopped sending). Two silences are not the link's, and the deadline
tells them apart before it fails safe:

1. **A backlog.** The samples arrived but were not read yet: asyncio's datagram transport reads one datagram per
   event-loop iteration, and a timer that came due while the app was held up runs before the backlog. At every
   check the deadline first reads everything waiting (``drain``); a sample in it re-arms the deadline.
2. **The app's own pause.** The silence is measured in the app's *running* time. While the source is silent the
   deadline checks every fifth of its span; a check that runs more than two check periods after the previous
   one means the app itself was not running in between (a descheduled process, a paused VM — and a vehicle on
   the same machine, an emulator or SITL, may have been paused with it), and only one check period of that gap
   is counted as silence. So the source is declared silent after one span of the app's running time, and a
   pause of the machine is not taken for a silent link, wherever the pause falls in the span.

A real silence is never hidden: a vehicle that is silent while the app runs is declared silent after exactly one
span (plus at most one check period), and however the app is paused the declaration comes at the latest
``max_pause`` [s] of local time after that (default 0.5 s, half PX4's default offboard-loss time COM_OF_LOSS_T).
Pauses are reported through ``on_held_up(ms)`` (the summary's ``app_held_up``).

All times are local monotonic seconds of the event loop (``loop.time()``); the caller converts the vehicle-time
limit into the span (see :class:`offboard.telemetry.state.VehicleClock`).

A sample re-arms the deadline without touching the event loop's timers (it used to cancel one and schedule
another at every ATTITUDE: a cancelled handle left in the loop's heap per sample). The pending timer is kept; when
it falls before the check that the newest sample makes due, it only moves itself there. The checks are made at
the same times as before — one check period after the last sample, then every check period — and judge the same.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable

__all__ = ["CHECKS_PER_SPAN", "MAX_PAUSE_S", "StalenessDeadline", "pause_message", "silence_message"]

CHECKS_PER_SPAN = 5  # checks of a silent source per span
MAX_PAUSE_S = 0.5  # s of local time the app's own pauses may add to a silence, at most
SETTLE_RECHECK_S = 0.001  # s: a check deferred while the link keeps a backlog (see StalenessDeadline)
_EARLY_S = 1e-6  # s: a timer falling this much before the check due has been overtaken by a sample


def silence_message(source: str, limit: float, after_pause: bool) -> str:
    """The failsafe reason for ``source`` silent beyond ``limit`` [s of vehicle time]."""
    why = " (the app itself was also held up during it)" if after_pause else ""
    return f"stale {source}: none for more than {limit * 1e3:.0f} ms of vehicle time (link lost?){why}"


def pause_message(source: str, seconds: float) -> str:
    """What to tell the user when the app finds itself held up ``seconds`` [s] while ``source`` is silent."""
    return (f"the app was held up {seconds * 1e3:.0f} ms while waiting for {source} (descheduled or paused): "
            "that time is not counted as silence of the link")


class StalenessDeadline:
    """Silence timer of a source, re-armed by :meth:`arm` at every sample; counts the app's running time only.

    Parameters
    ----------
    on_silent : callable
        ``on_silent(after_pause: bool)``, called once when the source is declared silent; ``after_pause`` says
        the app itself was held up during the silence (the message should say so).
    drain : callable, optional
        Reads and handles everything already waiting on the link now (returns the count); its handlers re-arm
        the deadline through :meth:`arm` when a sample of the source is among them. A negative count means the
        link keeps a backlog for a moment (it settles the app after a message, ``MavlinkBackend._settle``): the
        check is then made again 1 ms later instead of judging without it.
    on_held_up : callable, optional
        ``on_held_up(ms)``: the app was found held up for about ``ms`` [ms] while the source was silent.
    on_pause : callable, optional
        ``on_pause(seconds)``: the first pause of a silence was found and nothing was waiting (for a message).
    max_pause : float
        Local seconds [s] the app's own pauses may add to one silence, at most (> 0).
    """

    def __init__(
        self,
        on_silent: Callable[[bool], None],
        drain: Callable[[], int] | None = None,
        on_held_up: Callable[[float], None] | None = None,
        on_pause: Callable[[float], None] | None = None,
        max_pause: float = MAX_PAUSE_S,
    ) -> None:
        if not max_pause > 0.0:
            raise ValueError(f"max_pause must be > 0 s, got {max_pause}")
        self._on_silent = on_silent
        self._drain = drain
        self._on_held_up = on_held_up
        self._on_pause = on_pause
        self._max_pause = float(max_pause)
        self._handle: asyncio.TimerHandle | None = None
        self._due = 0.0  # local time the next check is due (the pending timer may fall before: it then moves)
        self._arms = 0  # samples so far (a drain that re-armed is told by a change)
        self._span = 0.0
        self._since = 0.0  # local time of the last sample
        self._last_check = 0.0
        self._running = 0.0  # s of silence counted (the app running)
        self._paused = 0.0  # s of the silence the app was held up

    @property
    def armed(self) -> bool:
        """True while a deadline is running."""
        return self._handle is not None and not self._handle.cancelled()

    @property
    def span(self) -> float:
        """Local seconds of running time the deadline was armed for."""
        return self._span

    def arm(self, span: float) -> None:
        """(Re)start the deadline for ``span`` [s] of the app's running time from now: a sample arrived."""
        loop = asyncio.get_running_loop()
        now = loop.time()
        self._span = float(span)
        self._since = self._last_check = now
        self._running = self._paused = 0.0
        self._arms += 1
        self._due = due = now + self._step
        h = self._handle
        if h is None or h.when() > due:  # none pending, or one that would fall after the check now due
            if h is not None:
                h.cancel()
            self._handle = loop.call_at(due, self._check)

    def _schedule(self, loop: asyncio.AbstractEventLoop, delay: float) -> None:
        self._due = loop.time() + delay
        self._handle = loop.call_at(self._due, self._check)

    def cancel(self) -> None:
        """Stop the deadline (the flight is over, or the source no longer matters)."""
        if self._handle is not None:
            self._handle.cancel()
            self._handle = None

    @property
    def _step(self) -> float:
        return self._span / CHECKS_PER_SPAN

    def _check(self) -> None:
        if self._handle is None:
            return
        loop = asyncio.get_running_loop()
        now = loop.time()
        if now < self._due - _EARLY_S:  # a sample came after this timer was set: the check is due later
            self._handle = loop.call_at(self._due, self._check)
            return
        gap = now - self._last_check
        self._last_check = now
        step = self._step
        pause = gap - step if gap > 2.0 * step else 0.0
        self._running += gap - pause
        first_pause = pause > 0.0 and self._paused == 0.0
        self._paused += pause
        if pause > 0.0 and self._on_held_up is not None:
            self._on_held_up(pause * 1e3)
        arms = self._arms
        if self._drain is not None and self._drain() < 0:
            if self._handle is not None:
                self._schedule(loop, SETTLE_RECHECK_S)
            return
        if self._handle is None:  # the flight ended during the drain: cancelled
            return
        if self._arms != arms:  # a sample in the backlog re-armed it: the next check is one period after it
            self._handle = loop.call_at(self._due, self._check)
            return
        if first_pause and self._on_pause is not None:
            self._on_pause(pause)
        silent_for = now - self._since
        if self._running >= self._span * (1.0 - 1e-9) or silent_for >= self._span + self._max_pause:
            self._handle = None
            self._on_silent(self._paused > 0.0)
            return
        self._schedule(loop, min(step, self._span - self._running))
