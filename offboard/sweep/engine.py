"""A sweep from its design to its table: resolve and validate every case, skip those already in the table, run
the rest in tasks on an :class:`~offboard.sweep.executor.Executor`, record each as it finishes.

1. :func:`plan`: the design's values written into the runner's base document (:mod:`offboard.sweep.document`),
   each resolved case validated by the runner *before anything runs* (a scenario: every rule of its file and of
   the desired body, eq. 36 included); the invalid ones are listed, recorded as ``invalid`` and skipped, or, with
   ``strict``, the sweep is refused. A grid larger than ``max_cases`` is refused unless ``yes``.
2. :func:`run_sweep`: the table in the output directory is read back (one of another kind or version is
   refused), the cases whose key it holds (``ok`` or ``error``) are not run again, the others run; the table is
   rewritten after every task, so an interrupted sweep resumes where it stopped.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from offboard.sweep.case import CaseOutcome, Runner, SweepCase
from offboard.sweep.design import Axis, grid, random_design
from offboard.sweep.document import PathError, case_key, get_path, with_values
from offboard.sweep.executor import Executor
from offboard.sweep.progress import ProgressBar
from offboard.sweep.provenance import git_commit, package_version
from offboard.sweep.table import ResultTable, SweepError

__all__ = ["DEFAULT_MAX_CASES", "Plan", "SweepSummary", "plan", "run_sweep"]

DEFAULT_MAX_CASES = 5000
"""Cases a design may have without ``--yes``."""

SEED_PATH = "seed"
"""The swept path of the case seed (``--grid seed=1,2,3``); not a path of the document."""


@dataclass
class Plan:
    """The resolved design: the valid cases and the refused ones (with the reason)."""

    axes: list[Axis]
    random: bool
    cases: list[SweepCase]
    invalid: list[tuple[SweepCase, str]] = field(default_factory=list)

    @property
    def size(self) -> int:
        return len(self.cases) + len(self.invalid)


@dataclass
class SweepSummary:
    """What a sweep did."""

    table: Path
    total: int
    ran: int
    resumed: int
    ok: int
    failed: int
    invalid: int
    wall_s: float
    plots: list[Path] = field(default_factory=list)


def plan(runner: Runner, axes: Sequence[Axis], *, random_n: int | None = None, seed: int = 0,
         max_cases: int = DEFAULT_MAX_CASES, yes: bool = False, strict: bool = False,
         fixed: Mapping[str, Any] | None = None) -> Plan:
    """Resolve and validate the design (see the module docstring).

    Parameters
    ----------
    runner : Runner
    axes : sequence of Axis
        The swept inputs (``seed`` sweeps the case seed).
    random_n : int, optional
        A random design of that many cases (seeded by ``seed``) instead of the grid.
    seed : int
        The design's seed (random designs) and every case's seed unless ``seed`` is swept.
    max_cases, yes : int, bool
        A design of more than ``max_cases`` cases is refused unless ``yes``.
    strict : bool
        Refuse the sweep if any case is invalid (default: list and skip them).
    fixed : mapping, optional
        ``{path: value}`` written into every case before the design's values (``--set``).

    Raises
    ------
    SweepError
        For a design that is empty or too large, a path the document does not have, or (``strict``) invalid cases.
    """
    axes = list(axes)
    combos = random_design(axes, random_n, seed) if random_n is not None else grid(axes)
    if not combos:
        raise SweepError("the design has no case")
    if len(combos) > max_cases and not yes:
        raise SweepError(f"the design has {len(combos)} cases, more than the cap of {max_cases}: add --yes to run "
                         "them all (or --max-cases N)")
    base = runner.base()
    known = runner.known_keys
    fixed = dict(fixed or {})
    cases: list[SweepCase] = []
    invalid: list[tuple[SweepCase, str]] = []
    for i, values in enumerate(combos):
        case_seed = int(values.get(SEED_PATH, seed))
        values = {p: v if p == SEED_PATH else _like(base, p, v) for p, v in values.items()}
        doc_values = {**fixed, **{p: v for p, v in values.items() if p != SEED_PATH}}
        try:
            doc = with_values(base, doc_values, known)
        except PathError as exc:
            raise SweepError(f"--grid/--set: {exc}") from None
        case = SweepCase(case_key(runner.kind, doc, case_seed, package_version()), i + 1, values, doc, case_seed)
        try:
            runner.validate(doc)
        except ValueError as exc:
            invalid.append((case, str(exc)))
            continue
        cases.append(case)
    keys = [c.key for c in cases] + [c.key for c, _ in invalid]
    if len(set(keys)) != len(keys):
        raise SweepError("the design gives the same case twice (two combinations resolve to the same inputs): give "
                         "each value once")
    if strict and invalid:
        raise SweepError(f"{len(invalid)} of {len(combos)} cases are invalid (--strict); the first: "
                         f"{_values_text(invalid[0][0].values)}: {invalid[0][1]}")
    return Plan(axes, random_n is not None, cases, invalid)


def _like(base: Mapping[str, Any], path: str, value: Any) -> Any:
    """``value`` with the number type of the base document's value at ``path``: an integer where the base holds a
    float becomes that float (``1`` and ``1.0`` then give the same case and key), also inside arrays."""
    try:
        ref = get_path(base, path)
    except PathError:
        return value
    if isinstance(ref, float) and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if isinstance(ref, list) and isinstance(value, list) and ref and all(isinstance(r, float) for r in ref):
        return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
    if isinstance(ref, float | int) and not isinstance(ref, bool) and isinstance(value, list) and \
            all(isinstance(v, int | float) and not isinstance(v, bool) for v in value):
        return [float(v) for v in value]  # a matrix given as numbers where the base has one number
    return value


def _values_text(values: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v!r}" for k, v in values.items())


def run_sweep(runner: Runner, the_plan: Plan, out_dir: Path, executor: Executor, *,
              stream: TextIO | None = None, show_progress: bool = True, retry_failed: bool = False,
              on_table: Callable[[ResultTable], None] | None = None) -> tuple[SweepSummary, ResultTable]:
    """Run the plan's cases not yet in ``out_dir``'s table (``retry_failed``: and those that failed there); write
    the table; return what was done and the table.

    Raises
    ------
    SweepError
        If the output directory holds a table of another kind or version, or the executor refuses (a cluster of
        another version, Ray missing).
    """
    stream = stream if stream is not None else sys.stderr
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    inputs = [a.path for a in the_plan.axes if a.path != SEED_PATH]
    table = ResultTable.open(out_dir, runner.kind, package_version(), git_commit(), inputs)
    for case, why in the_plan.invalid:
        table.add(case, None, why)
        print(f"offboard sweep: invalid, skipped: case {case.index} ({_values_text(case.values)}): {why}",
              file=stream)
    todo = [c for c in the_plan.cases if not table.done(c.key, retry_failed)]
    resumed = len(the_plan.cases) - len(todo)
    if resumed:
        print(f"offboard sweep: {resumed} case(s) already in {table.csv_path}, not run again", file=stream)
    table.write()
    bar = ProgressBar(len(todo), stream) if show_progress and todo else None
    by_key = {c.key: c for c in todo}
    counts = {"ok": 0, "error": 0, "done": 0}

    def done(_: int, outcomes: list[CaseOutcome]) -> None:
        for o in outcomes:
            table.add(by_key[o.key], o)
            counts["ok" if o.status == "ok" else "error"] += 1
            counts["done"] += 1
        table.write()
        if on_table is not None:
            on_table(table)
        if bar is not None:
            bar.update(counts["done"], counts["error"])

    def progress(cases_done: float) -> None:
        if bar is not None:
            bar.update(cases_done)

    executor.run(runner, todo, done, progress)
    if bar is not None:
        bar.close()
    table.write()
    wall = time.perf_counter() - t0
    return SweepSummary(table.csv_path, the_plan.size, len(todo), resumed, counts["ok"], counts["error"],
                        len(the_plan.invalid), wall), table
