"""One case of a sweep, what a runner returns for it, and the runner protocol the sweep drives.

A runner knows one kind of case (a scenario of the simulator, an emulator flight): its base inputs document, how
to validate a resolved document before anything runs, and how to run a list of cases (batched, or one by one).
It must be picklable (Ray sends it to the workers) and deterministic: a case's outcome depends only on its
resolved document and seed.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

__all__ = ["CaseOutcome", "ProgressFn", "Runner", "SweepCase"]

ProgressFn = Callable[[float], None]
"""``progress(fraction)``: the share [0, 1] of a task's work done (for the progress bar)."""


@dataclass(frozen=True)
class SweepCase:
    """A resolved case.

    Attributes
    ----------
    key : str
        :func:`offboard.sweep.document.case_key` of the resolved document, seed and version.
    index : int
        Its place in the design, counted from 1 (the table's ``index``, "case N" in messages), as ``--case``
        and ``offboard scenario`` count a file's ``[[case]]`` tables.
    values : dict
        The swept inputs, ``{path: value}``.
    doc : dict
        The fully resolved inputs document.
    seed : int
        The case's seed (the emulator's ``--seed`` of a flight; a scenario of the simulator draws nothing).
    """

    key: str
    index: int
    values: dict[str, Any]
    doc: dict[str, Any]
    seed: int


@dataclass
class CaseOutcome:
    """What running a case gave.

    Attributes
    ----------
    key : str
        The case's key.
    status : str
        ``"ok"``, or ``"error"`` (the case ran and failed: diverged, failed safe, crashed; ``error`` says why).
    metrics : dict
        Metric name → value (numbers, booleans, None); empty on error.
    error : str
    notes : list of str
        Warnings about the case (e.g. a thrust beyond the vehicle's rotors).
    wall_s : float
        Wall time [s] the case took (a batch's wall time shared evenly among its cases).
    """

    key: str
    status: str
    metrics: dict[str, Any] = field(default_factory=dict)
    error: str = ""
    notes: list[str] = field(default_factory=list)
    wall_s: float = 0.0


class Runner(Protocol):
    """What :func:`offboard.sweep.engine.run_sweep` needs from a kind of case."""

    kind: str
    """e.g. ``"scenario:fig6"`` or ``"flight:slide"``: a table of another kind is refused on resume."""
    known_keys: Mapping[str, set[str]] | None
    """Table path → keys it may hold (to refuse a misspelt ``--grid`` path at once), or None."""
    chunk_size: int
    """Most cases in one task (a batch); 1 for a runner that runs cases one by one."""
    metric_docs: Mapping[str, str]
    """Metric name → one-line definition with unit (for ``--plot`` and the docs)."""

    def base(self) -> dict[str, Any]:
        """The base inputs document (a fresh copy)."""
        ...

    def validate(self, doc: dict[str, Any]) -> None:
        """Raise ValueError, with a message that says what to change, if the resolved document is invalid."""
        ...

    def run(self, cases: Sequence[SweepCase], progress: ProgressFn) -> list[CaseOutcome]:
        """Run the cases (in one process); one outcome per case, in order. A failing case is an outcome with
        status ``"error"``, never an exception."""
        ...
