"""The staleness deadline of a telemetry source that drives the loop (ATTITUDE): a timer re-armed at every sample.

When it runs out, the source has been silent for its limit: the app stops commanding (the link is lost, or the
vehicle stopped sending). Two silences are not the link's, and the deadline tells them apart before it fails
safe:

1. **A backlog.** The samples arrived but were not read yet: asyncio's datagram transport reads one datagram per
   event-loop iteration, and a timer that came due while the app was held up runs before the backlog. The
   deadline first reads everything waiting (``drain``); a sample in it re-arms the deadline.
2. **The app's own pause.** Nothing waits, but the timer runs more than ``held_up_fraction`` of its span late:
   the app itself was not running (a descheduled process, a paused VM), and the vehicle, if it shares the
   machine, may have been paused with it. The deadline is re-armed once for one more span of the app's own
   running time. A silent link then fails safe at most one span plus the pause later; a second deadline in a
   row that runs out fails safe whatever its lateness.

Both cases are reported through ``on_held_up(ms)`` (the summary's ``app_held_up``) and never hide a real link
loss: a vehicle that is silent while the app runs is declared silent after exactly one span.

All times are local monotonic seconds of the event loop (``loop.time()``); the caller converts the vehicle-time
limit into the span (see :meth:`offboard.state.VehicleClock`).
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable

__all__ = ["HELD_UP_FRACTION", "StalenessDeadline"]

HELD_UP_FRACTION = 0.5  # a deadline running later than this fraction of its span: the app itself was held up


class StalenessDeadline:
    """One-shot silence timer of a source, re-armed by :meth:`arm` at every sample.

    Parameters
    ----------
    on_silent : callable
        ``on_silent(after_pause: bool)``, called once when the source is declared silent; ``after_pause`` says
        the app itself had been held up just before (the message should say so).
    drain : callable, optional
        Reads and handles everything already waiting on the link now (returns the count); its handlers re-arm
        the deadline through :meth:`arm` when a sample of the source is among them.
    on_held_up : callable, optional
        ``on_held_up(ms)``: the app was held up about ``ms`` [ms] (a backlog was found, or the timer ran late).
    on_pause : callable, optional
        ``on_pause(late_s)``: the one extra span after a late timer begins (for a message to the user).
    held_up_fraction : float
        Lateness, as a fraction of the span, beyond which the app counts as held up (0 < f; default 0.5).
    """

    def __init__(
        self,
        on_silent: Callable[[bool], None],
        drain: Callable[[], int] | None = None,
        on_held_up: Callable[[float], None] | None = None,
        on_pause: Callable[[float], None] | None = None,
        held_up_fraction: float = HELD_UP_FRACTION,
    ) -> None:
        if not held_up_fraction > 0.0:
            raise ValueError(f"held_up_fraction must be > 0, got {held_up_fraction}")
        self._on_silent = on_silent
        self._drain = drain
        self._on_held_up = on_held_up
        self._on_pause = on_pause
        self._fraction = float(held_up_fraction)
        self._handle: asyncio.TimerHandle | None = None
        self._span = 0.0
        self._grace = False

    @property
    def armed(self) -> bool:
        """True while a deadline is running."""
        return self._handle is not None and not self._handle.cancelled()

    @property
    def span(self) -> float:
        """Local seconds the running deadline was armed for."""
        return self._span

    def arm(self, span: float) -> None:
        """(Re)start the deadline for ``span`` local seconds from now: a sample of the source arrived."""
        self._start(span, grace=False)

    def cancel(self) -> None:
        """Stop the deadline (the flight is over, or the source no longer matters)."""
        if self._handle is not None:
            self._handle.cancel()
            self._handle = None

    def _start(self, span: float, grace: bool) -> None:
        if self._handle is not None:
            self._handle.cancel()
        self._span, self._grace = float(span), grace
        self._handle = asyncio.get_running_loop().call_later(self._span, self._fire)

    def _held(self, ms: float) -> None:
        if self._on_held_up is not None:
            self._on_held_up(ms)

    def _fire(self) -> None:
        handle = self._handle
        if handle is None:
            return
        late = max(0.0, asyncio.get_running_loop().time() - handle.when())
        if self._drain is not None:
            self._drain()
        if self._handle is not handle:  # a sample in the backlog re-armed it (or the flight ended: cancelled)
            if self._handle is not None:
                self._held((late + self._span) * 1e3)
            return
        if late > self._fraction * self._span and not self._grace:
            self._held(late * 1e3)
            if self._on_pause is not None:
                self._on_pause(late)
            self._start(self._span, grace=True)
            return
        after_pause = self._grace
        self._handle = None
        self._on_silent(after_pause)
