"""The order of the tests for the pytest-xdist pool: recorded durations, dealt so that the workers finish together.

pytest-xdist's ``worksteal`` hands each of its ``k`` workers a contiguous share of the collection (the first
``n // k`` tests to the first worker, and so on), each worker runs its share in order, and an idle worker steals
the second half of the longest remaining queue, *from its end*. Sorted longest first (the old ``LONG_TESTS``),
the first worker got every long flight and the second only short tests; and a test missing from that list (a
parametrised id) ran wherever it was collected. :func:`order` instead deals the tests into ``k`` lanes of those
exact sizes, longest first, each to the lane with the least recorded time (LPT), and sorts every lane longest
first: each worker starts on its own long flights, and what is stolen at the end is short.

Tests that share a module-scoped fixture (one flight read by several tests) stay together, in collection order:
split across lanes, the flight would fly once per lane.

The figures are CPU seconds of each test (its process, its reaped children and the fork server's children,
tests/prefork.py), in :data:`DURATIONS_FILE`: the pool is CPU-bound on two cores, so CPU is what a test costs a
worker whatever the machine's load. Record them again with::

    IDAPBC_RECORD_DURATIONS=out/durations make test      # one line per test and process
    .venv/bin/python -m tests.durations out/durations    # writes DURATIONS_FILE

Only the order depends on them: a test missing from the file counts :data:`DEFAULT_S`.
"""

from __future__ import annotations

import json
import os
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parent.parent
DURATIONS_FILE = ROOT / "tests" / "data" / "durations.json"
DEFAULT_S = 0.1
"""CPU-s of a test not in the file (about the median of the suite's tests)."""
RECORD_MIN_S = 0.3
"""Tests below this many CPU-s are not written to the file (they count :data:`DEFAULT_S`)."""
ENV_RECORD = "IDAPBC_RECORD_DURATIONS"
"""A directory: every pytest process appends one JSON line per test to ``<pid>.jsonl`` there."""


def load(path: Path = DURATIONS_FILE) -> dict[str, float]:
    """``{node id: CPU-s}`` of the recorded file; ``{}`` if it is absent."""
    if not path.is_file():
        return {}
    doc = json.loads(path.read_text())
    tests = doc.get("tests")
    if not isinstance(tests, dict) or not all(isinstance(v, int | float) and v >= 0 for v in tests.values()):
        raise ValueError(f"{path}: 'tests' must map node ids to non-negative seconds; record it again "
                         f"(python -m tests.durations DIR)")
    return {str(k): float(v) for k, v in tests.items()}


def lane_sizes(n: int, k: int) -> list[int]:
    """How many of ``n`` tests worksteal's first schedule sends to each of ``k`` workers (``n // k`` to the first,
    then the rest alike: ``xdist.scheduler.worksteal.WorkStealingScheduling.check_schedule``)."""
    if k < 1:
        raise ValueError(f"k must be at least 1 worker, got {k}")
    sizes = []
    for i in range(k):
        sizes.append((n - sum(sizes)) // (k - i))
    return sizes


@dataclass
class _Unit:
    """Tests that must run one after the other on one worker (a shared module-scoped fixture), or one test."""

    items: list[Any]
    seconds: float
    first: int  # collection index of its first test: ties keep collection order


def order(items: Sequence[Any], seconds: Callable[[Any], float], group: Callable[[Any], str | None],
          workers: int) -> list[Any]:
    """``items`` reordered for ``workers`` worksteal workers (see the module docstring).

    Parameters
    ----------
    items : sequence
        The collected tests, in collection order.
    seconds : callable
        A test's recorded cost [CPU-s].
    group : callable
        A key shared by the tests that must stay together (a module-scoped fixture), or None.
    workers : int
        The pool's workers (1: the whole collection longest first).

    Returns
    -------
    list
        The same items: lane 1's tests, then lane 2's, …, each lane longest first, the lanes' sizes those of
        :func:`lane_sizes` whenever the groups allow it.
    """
    units: list[_Unit] = []
    by_key: dict[str, _Unit] = {}
    for i, item in enumerate(items):
        key = group(item)
        if key is not None and key in by_key:
            by_key[key].items.append(item)
            by_key[key].seconds += seconds(item)
            continue
        unit = _Unit([item], seconds(item), i)
        units.append(unit)
        if key is not None:
            by_key[key] = unit
    units.sort(key=lambda u: (-u.seconds, u.first))
    if workers <= 1:
        return [it for u in units for it in u.items]
    sizes = lane_sizes(len(items), workers)
    lanes: list[list[_Unit]] = [[] for _ in range(workers)]
    load = [0.0] * workers
    room = list(sizes)
    for u in units:
        fits = [j for j in range(workers) if room[j] >= len(u.items)] or [max(range(workers), key=room.__getitem__)]
        j = min(fits, key=lambda j: (load[j], j))
        lanes[j].append(u)
        load[j] += u.seconds
        room[j] -= len(u.items)
    return [it for lane in lanes for u in lane for it in u.items]


# ------------------------------------------------------------------------------------------------ recording
def _server_cpu() -> float:
    """CPU-s of this process's fork server and of its reaped children (``/proc/PID/stat`` utime … cstime)."""
    try:
        from tests.prefork import _Server

        proc = _Server._proc
        if proc is None:
            return 0.0
        fields = Path(f"/proc/{proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        return sum(int(fields[i]) for i in (11, 12, 13, 14)) / os.sysconf("SC_CLK_TCK")
    except (OSError, ImportError, ValueError, IndexError):
        return 0.0


class Recorder:
    """A pytest plugin: one JSON line per test (node id, CPU-s, wall-s) to ``DIR/<pid>.jsonl``."""

    def __init__(self, directory: Path) -> None:
        self.path = directory / f"{os.getpid()}.jsonl"
        directory.mkdir(parents=True, exist_ok=True)

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(self, item: Any, nextitem: Any) -> Iterator[None]:
        t0, s0, w0 = os.times(), _server_cpu(), time.monotonic()
        yield
        t1, s1 = os.times(), _server_cpu()
        cpu = (t1.user - t0.user + t1.system - t0.system + t1.children_user - t0.children_user
               + t1.children_system - t0.children_system + s1 - s0)
        with self.path.open("a") as f:
            f.write(json.dumps({"id": item.nodeid, "cpu_s": round(cpu, 3),
                                "wall_s": round(time.monotonic() - w0, 3)}) + "\n")



def merge(directory: Path, out: Path = DURATIONS_FILE, note: str = "") -> dict[str, float]:
    """The recorded lines of ``directory`` as :data:`DURATIONS_FILE` (tests of at least :data:`RECORD_MIN_S`)."""
    tests: dict[str, float] = {}
    for f in sorted(directory.glob("*.jsonl")):
        for line in f.read_text().splitlines():
            rec = json.loads(line)
            tests[rec["id"]] = max(tests.get(rec["id"], 0.0), float(rec["cpu_s"]))
    kept = {k: round(v, 1) for k, v in sorted(tests.items(), key=lambda kv: (-kv[1], kv[0])) if v >= RECORD_MIN_S}
    doc = {"about": "CPU seconds per test (its process, its children, the fork server's children): only the order "
                    "of the pool depends on them (tests/durations.py)", "recorded": note, "tests": kept}
    out.write_text(json.dumps(doc, indent=1) + "\n")
    return kept


if __name__ == "__main__":
    if len(sys.argv) not in (2, 3):
        sys.exit("usage: python -m tests.durations DIR [NOTE]  (DIR: what IDAPBC_RECORD_DURATIONS recorded)")
    got = merge(Path(sys.argv[1]), note=sys.argv[2] if len(sys.argv) == 3 else "")
    print(f"{DURATIONS_FILE}: {len(got)} tests, {sum(got.values()):.0f} CPU-s")
