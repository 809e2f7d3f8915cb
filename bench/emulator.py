"""Emulator figures for `make bench` (issue 3, issue 23): CPU share at real time, maximum speed-up, CPU per simulated
second."""

from __future__ import annotations

from collections.abc import Callable


def main(emit: Callable[[str, float, str], None]) -> None:
    from sim.emulator.bench import emulator_benchmarks

    figs = emulator_benchmarks()
    emit("emulator_cpu_share", figs["emulator_cpu_share"], "of one core")
    emit("emulator_max_speedup", figs["emulator_max_speedup"], "x real time")
    emit("emulator_cpu_s_per_sim_s", figs["emulator_cpu_s_per_sim_s"], "CPU s per simulated s (--speedup max)")
