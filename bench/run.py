"""`make bench`: one line per figure, ``name: value unit``. Goals are in the README's benchmark table.

Figures are medians over repeated batches so a noisy shared machine moves them little; they are measured, never
asserted (speed goals are checked by reading these lines, not by timed tests).
"""

from __future__ import annotations

import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))


def emit(name: str, value: float, unit: str) -> None:
    text = str(int(value)) if float(value).is_integer() and abs(value) < 1e12 else f"{value:.4g}"
    print(f"{name}: {text} {unit}".rstrip(), flush=True)


def median_per_call(fn: Callable[[], object], calls: int = 2000, batches: int = 25) -> float:
    """Median over ``batches`` of the mean wall time [s] of one call in a batch of ``calls``."""
    per = []
    for _ in range(batches):
        t0 = time.perf_counter()
        for _ in range(calls):
            fn()
        per.append((time.perf_counter() - t0) / calls)
    return statistics.median(per)


def bench_controller() -> None:
    from offboard.physics import DesiredPhysics, IdaPbcController, VehicleParams

    vp = VehicleParams(1.0, (0.025, 0.025, 0.03), k_d=1.0)
    dp = DesiredPhysics(0.5, (1, 1, 1), (5.5, 5.5, 5.5), 10.0, (50, 50, 50), (0.0, -0.15, 0.0))
    ctrl = IdaPbcController(vp, dp)
    args = ((0.1, -0.2, -1.0), (0.3, 0.0, -0.1), (0.02, -0.14, 0.3), (0.1, -0.2, 0.05), (0.4, 0.0, 19.0),
            (0.0, 3.8, 0.0), (19.62, 0.0, 0.0, 0.0))
    step = ctrl.step
    emit("controller_step_us", 1e6 * median_per_call(lambda: step(*args)), "us")


def bench_observer() -> None:
    from offboard.physics import VehicleParams
    from offboard.physics.observer import ObserverParams, WrenchObserver

    obs = WrenchObserver(VehicleParams(1.0, (0.025, 0.025, 0.03)), ObserverParams(10.0, 10.0, (0.5, 0.5, 0.5)))
    clock = [0.0]

    def one() -> None:
        clock[0] += 0.004
        obs.update(clock[0], (0.3, 0.0, -0.1), (0.1, -0.2, 0.05), (0.1, -0.14, 0.98), 19.0, (0.01, -0.02, 0.0))

    emit("observer_step_us", 1e6 * median_per_call(one), "us")


def main() -> int:
    emit("cpu_cores", os.cpu_count() or 0, "cores")
    bench_controller()
    bench_observer()
    # bench.floor right after bench.loop: the pure-Python floor beside the app's CPU per cycle (docs/cpu.md)
    for extra in ("bench.physics", "bench.sweep", "bench.emulator", "bench.loop", "bench.floor"):
        try:
            module = __import__(extra, fromlist=["main"])
        except ModuleNotFoundError as exc:
            if exc.name == extra:
                continue
            raise
        module.main(emit)
    wall = ROOT / "out" / "make_test_wall_s"  # written by `make test` (Makefile)
    if wall.exists():
        text = wall.read_text().splitlines()
        emit("make_test_wall_s", float(text[0].split()[0]), "s")
        # which tree that was (tests/suite.py writes it): an in-tree run, a fresh clone, another commit than HEAD
        print(f"# make_test_wall_s: pytest's wall time of the last make test in {ROOT}, "
              f"{text[1] if len(text) > 1 else 'commit not recorded'}", flush=True)
    else:
        print("# make_test_wall_s: run `make test` first (it writes out/make_test_wall_s)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
