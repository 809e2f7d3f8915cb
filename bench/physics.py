"""Physics-core figures for `make bench`: one fig6 case wall time (issue 2)."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable


def main(emit: Callable[[str, float, str], None]) -> None:
    from sim.scenarios import load_scenario, run_case

    scenario = load_scenario("fig6")  # imports and file reading excluded from the timing
    run_case(scenario, 0)  # warm-up
    walls = []
    for _ in range(7):
        t0 = time.perf_counter()
        run_case(scenario, 0)  # m_d = 0.5 kg, N = I, 10 s simulated, controller at 1 kHz
        walls.append(time.perf_counter() - t0)
    emit("fig6_wall_s", statistics.median(walls), "s")
