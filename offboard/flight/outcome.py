"""How a run ends: its kind (exit code), the reason said, and the event the supervisor's waits end on.

The first reason wins: a failsafe after a Ctrl-C does not change the exit code of the Ctrl-C, and the
end of a task after a failsafe does not hide the failsafe.
"""

from __future__ import annotations

import asyncio
from dataclasses import dataclass, field

__all__ = ["EXIT_CODES", "RunEnd"]

EXIT_CODES = {"ok": 0, "refused": 2, "failsafe": 3, "timeout": 3, "aborted": 3, "yielded": 4, "interrupted": 0,
              "error": 1}
"""Process exit code of each kind of end: 0 done / Ctrl-C, 1 link error, 2 refused, 3 failsafe, a task's phase
timed out, or a task aborted to its hold at a bound of its own (the reason says what was not met), 4 yielded."""


@dataclass
class RunEnd:
    """The end of a run (see the module docstring): ``kind`` one of :data:`EXIT_CODES`, ``reason`` or None."""

    kind: str = "ok"
    reason: str | None = None
    done: asyncio.Event = field(default_factory=asyncio.Event)

    def set(self, kind: str, reason: str) -> bool:
        """End the run with ``kind`` and ``reason`` unless it has ended already; True when this call ended it."""
        first = self.reason is None
        if first:
            self.reason, self.kind = reason, kind
        self.done.set()
        return first

    def refuse(self, reason: str) -> None:
        """A refusal: keeps an earlier reason, and an earlier kind other than "ok"."""
        self.reason = self.reason or reason
        self.kind = "refused" if self.kind == "ok" else self.kind

    def error(self, reason: str, keep_reason: bool = False) -> None:
        """A link error or an unforeseen one (exit code 1)."""
        self.reason = (self.reason or reason) if keep_reason else reason
        self.kind = "error"

    @property
    def code(self) -> int:
        return EXIT_CODES[self.kind]
