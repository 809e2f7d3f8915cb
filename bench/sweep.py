"""Sweep figures for `make bench` (issue 14): 1000 distinct fig6 cases on a local Ray, start to table.

``sweep_fig6_1000_wall_s``: wall time [s] of ``offboard sweep fig6 --grid desired.mass=log:0.3:3:40
--grid desired.damping_thrust=lin:2:50:25`` (1000 cases, each the full 10 s at 1 kHz) into a fresh output
directory, Ray's start and stop included, one worker per core. ``sweep_cases_per_s_per_core``: those 1000 cases
over that wall time and the workers.
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

GRID = ("desired.mass=log:0.3:3:40", "desired.damping_thrust=lin:2:50:25")


def main(emit: Callable[[str, float, str], None]) -> None:
    from offboard.sweep.design import parse_axis
    from offboard.sweep.engine import plan, run_sweep
    from offboard.sweep.executor import Executor, ray_available

    if not ray_available():
        print("# sweep_fig6_1000_wall_s: Ray is not installed (pip install '.[sweep]')", flush=True)
        return
    from sim.sweep_scenario import ScenarioRunner

    workers = os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        runner = ScenarioRunner("fig6")
        the_plan = plan(runner, [parse_axis(g) for g in GRID])
        summary, _ = run_sweep(runner, the_plan, Path(d) / "sweep", Executor("ray", workers), show_progress=False)
        wall = time.perf_counter() - t0
    if summary.ok != 1000:
        print(f"# sweep_fig6_1000: {summary.ok} ok, {summary.failed} failed, {summary.invalid} invalid", flush=True)
    emit("sweep_fig6_1000_wall_s", wall, "s")
    emit("sweep_cases_per_s_per_core", summary.ran / wall / workers, "cases/s")


if __name__ == "__main__":
    import sys

    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

    def _emit(name: str, value: float, unit: str) -> None:
        print(f"{name}: {value:.4g} {unit}", flush=True)

    main(_emit)
