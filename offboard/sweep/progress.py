"""A text progress bar with an ETA for a sweep (stderr): redrawn in place on a terminal, a line now and then
otherwise (logs, CI)."""

from __future__ import annotations

import sys
import time
from typing import TextIO

__all__ = ["ProgressBar"]


def _clock(s: float) -> str:
    s = max(0.0, s)
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


class ProgressBar:
    """``[######....] 250/1000 cases 25% 12 s elapsed, ETA 36 s``.

    Parameters
    ----------
    total : int
        Cases to run.
    stream : text stream
        Where to draw (stderr).
    width : int
        Characters of the bar.
    every : float
        Seconds between lines when ``stream`` is not a terminal.
    """

    def __init__(self, total: int, stream: TextIO | None = None, width: int = 30, every: float = 5.0) -> None:
        self.total = max(0, int(total))
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.every = every
        self.t0 = time.monotonic()
        self.done = 0.0
        self._last = -1e9
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.failed = 0

    def text(self, now: float | None = None) -> str:
        """The bar as it would be drawn now."""
        now = time.monotonic() if now is None else now
        frac = 1.0 if self.total == 0 else min(1.0, self.done / self.total)
        full = round(frac * self.width)
        elapsed = now - self.t0
        eta = "ETA --" if frac <= 0.0 else f"ETA {_clock(elapsed * (1.0 - frac) / frac)}"
        fail = f", {self.failed} failed" if self.failed else ""
        return (f"[{'#' * full}{'.' * (self.width - full)}] {int(self.done)}/{self.total} cases {100 * frac:3.0f}% "
                f"{_clock(elapsed)} elapsed, {eta}{fail}")

    def update(self, done: float, failed: int | None = None) -> None:
        """Cases done so far (fractional within running tasks)."""
        self.done = max(self.done, float(done))
        if failed is not None:
            self.failed = failed
        now = time.monotonic()
        if self._tty:
            if now - self._last >= 0.2:
                self._last = now
                self.stream.write("\r" + self.text(now))
                self.stream.flush()
        elif now - self._last >= self.every:
            self._last = now
            self.stream.write(self.text(now) + "\n")
            self.stream.flush()

    def close(self) -> None:
        """Draw the final state and end the line."""
        now = time.monotonic()
        self.stream.write(("\r" if self._tty else "") + self.text(now) + "\n")
        self.stream.flush()
