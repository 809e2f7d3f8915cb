"""The whole suite as ``make test`` runs it: two pytest runs at once, every test in exactly one of them.

* **The lockstep pool**: every test not marked ``wall_time``, on ``--workers`` pytest-xdist workers. Lockstep flights
  compute all the time (app and emulator take turns) and repeat bit for bit whatever the load (docs/lockstep.md).
* **The wall-time run**: the tests marked ``wall_time`` (MAVSDK, MAVProxy, Ray, a cut link's silence), one after the
  other in one process beside the pool. They wait in wall time far more than they compute (measured on the 2-core
  machine: 114 s of wall time for 52 CPU-s), so a pool worker running one sat mostly idle; beside the pool they
  fill the cores' idle time instead. They are the real-time tests that pass beside two busy loops.

The pool's output streams; the wall-time run's is written to ``out/wall-time-tests.log`` and printed when both
have ended. The exit code is the pool's, or the wall-time run's when the pool passed. The selection is by marker
(``-m wall_time`` and ``-m "not wall_time"``), so the two runs together are the whole suite by construction.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import sys
import time
from pathlib import Path

MARKER = "wall_time"


WALL_TIME_NICE = -5
"""Niceness of the wall-time run (and of the emulators, apps and mavsdk_servers it starts): the real-time tests get
the CPU first when they need it, and the lockstep pool, which repeats bit for bit whatever its share, takes the rest.
Measured on the 2-core machine with this round's heavier pool (1 kHz lockstep flights over Zenoh): at equal
niceness the MAVSDK ArduPilot hover failed 1 run of 2 on a quiet machine (its callback thread stalled 415 ms: the
position went 570 ms stale against its 500 ms limit). Raising a priority needs root (CI runs as root); elsewhere the
run keeps the caller's niceness."""


def _pytest(*args: str) -> list[str]:
    return [sys.executable, "-m", "pytest", "-q", *args]


def _real_time_first() -> None:  # in the wall-time run's child, before it runs pytest
    with contextlib.suppress(PermissionError, OSError):
        os.nice(WALL_TIME_NICE)


def _provenance() -> str:
    """``commit <short hash> [with changes] at <UTC time>``: which tree the suite's wall time is of (make bench
    says it beside the figure); ``commit unknown`` outside a git checkout."""
    when = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True,
                              timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                               text=True, check=True, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return f"commit unknown at {when}"
    return f"commit {head}{' with changes' if dirty else ''} at {when}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m tests.suite", description=__doc__.splitlines()[0])
    p.add_argument("--workers", type=int, default=2, help="pytest-xdist workers of the lockstep pool (default 2)")
    p.add_argument("--dist", default="worksteal", help="pytest-xdist distribution of the pool (default worksteal)")
    p.add_argument("--out", type=Path, default=Path("out"), help="directory of the wall-time run's log and the "
                   "suite's wall time (default out)")
    args = p.parse_args(argv)
    if args.workers < 1:
        p.error(f"--workers must be at least 1, got {args.workers}")
    args.out.mkdir(parents=True, exist_ok=True)
    log_path = args.out / "wall-time-tests.log"
    t0 = time.monotonic()
    with log_path.open("w") as log:
        side = subprocess.Popen(_pytest("-m", MARKER, "-p", "no:xdist", "-p", "no:cacheprovider", "--durations=5"),
                                stdout=log, stderr=subprocess.STDOUT, preexec_fn=_real_time_first)
        try:
            pool = subprocess.run(_pytest("-m", f"not {MARKER}", "-n", str(args.workers), "--dist", args.dist,
                                          "--durations=15"), check=False).returncode
        except BaseException:  # Ctrl-C: the side run goes too
            side.terminate()
            side.wait()
            raise
        side_rc = side.wait()
    wall = time.monotonic() - t0
    print(f"\n---- the {MARKER} tests, run beside the pool ({log_path}) ----")
    print(log_path.read_text(), end="")
    (args.out / "make_test_wall_s").write_text(f"{wall:.0f} s of pytest in the last make test\n{_provenance()}\n")
    print(f"{wall:.1f} s of pytest in all (pool exit {pool}, {MARKER} run exit {side_rc})")
    return pool if pool != 0 else side_rc


if __name__ == "__main__":
    sys.exit(main())
