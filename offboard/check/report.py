"""The report of ``offboard check``: one line per thing checked, each with a verdict and the fix.

Verdicts: ``ok``; ``warn`` (the flight can go, but something is worth knowing or changing); ``FAIL`` (the flight
would be refused, or would be unsafe as configured). The vehicle is ready when no line FAILs (exit code 0, else 2).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

__all__ = ["FAIL", "OK", "VERDICTS", "WARN", "CheckLine", "CheckReport"]

OK, WARN, FAIL = "ok", "warn", "FAIL"
VERDICTS = (OK, WARN, FAIL)


@dataclass(frozen=True)
class CheckLine:
    """One thing checked.

    Parameters
    ----------
    name : str
        What was checked (``autopilot``, ``param COM_OF_LOSS_T``, ``rate ATTITUDE``, ``link budget`` …).
    verdict : str
        ``ok``, ``warn`` or ``FAIL``.
    text : str
        What was found, with its figures and units.
    fix : str
        What to change ("" when nothing is to be done).
    data : dict
        The figures for the JSON report (SI units: s, Hz, m, rad, B/s).
    """

    name: str
    verdict: str
    text: str
    fix: str = ""
    data: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.verdict not in VERDICTS:
            raise ValueError(f"check line verdict must be one of {', '.join(VERDICTS)}, got {self.verdict!r}")

    def render(self, width: int = 24) -> str:
        """``verdict  name  text; fix: …`` on one line."""
        fix = f"; fix: {self.fix}" if self.fix and self.verdict != OK else ""
        return f"{self.verdict:<4}  {self.name:<{width}}  {self.text}{fix}"

    def as_dict(self) -> dict[str, Any]:
        return {"name": self.name, "verdict": self.verdict, "text": self.text, "fix": self.fix, "data": self.data}


@dataclass
class CheckReport:
    """The lines of one check, in the order they were made."""

    lines: list[CheckLine] = field(default_factory=list)

    def add(self, line: CheckLine | None) -> None:
        """Append a line (None: nothing to say)."""
        if line is not None:
            self.lines.append(line)

    @property
    def ready(self) -> bool:
        """No line FAILs."""
        return not any(line.verdict == FAIL for line in self.lines)

    @property
    def exit_code(self) -> int:
        """0 ready, 2 not ready."""
        return 0 if self.ready else 2

    def line(self, name: str) -> CheckLine:
        """The line called ``name`` (KeyError when there is none)."""
        for line in self.lines:
            if line.name == name:
                return line
        raise KeyError(f"no check line {name!r}; lines: {', '.join(x.name for x in self.lines)}")

    def render(self) -> str:
        """The text report: one line per check, then the verdict."""
        width = max((len(x.name) for x in self.lines), default=10)
        fails = [x.name for x in self.lines if x.verdict == FAIL]
        warns = sum(1 for x in self.lines if x.verdict == WARN)
        tail = ("READY" if not fails else f"NOT READY ({len(fails)} FAIL: {', '.join(fails)})") + (
            f", {warns} warning{'s' if warns != 1 else ''}" if warns else "")
        return "\n".join([*(x.render(width) for x in self.lines), tail]) + "\n"

    def as_dict(self) -> dict[str, Any]:
        return {"ready": self.ready, "exit_code": self.exit_code, "lines": [x.as_dict() for x in self.lines]}
