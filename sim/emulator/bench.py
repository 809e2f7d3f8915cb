"""Benchmarks of the emulator, for ``bench/run.py``.

:func:`emulator_benchmarks` starts ``python -m sim`` twice as a subprocess on loopback (nothing else runs in it)
and reads the CPU and wall time the emulator itself reports for its serving period:

* ``emulator_cpu_share``: real time, 1 kHz physics, ATTITUDE at 250 Hz (plus PX4's default API-link streams),
  CPU seconds per wall second of one core (goal ≤ 0.06). On a shared machine it moves with the load: each wake-up
  of the real-time loop starts with cold caches (docs/cpu.md, the emulator's section);
* ``emulator_max_speedup``: ``--speedup max`` with the default streams, simulated seconds per wall second
  (goal ≥ 20);
* ``emulator_cpu_s_per_sim_s``: the same run's CPU seconds per simulated second (the cost of the work itself, with
  no wait between steps: what a lockstep flight pays per simulated second, less its share of the waits).
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys
from pathlib import Path

__all__ = ["emulator_benchmarks", "run_emulator_for_stats"]

ROOT = Path(__file__).resolve().parents[2]


def run_emulator_for_stats(*args: str, timeout: float = 120.0) -> dict:
    """Run ``python -m sim ARGS`` (with a sink for the API link) to completion; returns its final stats line."""
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    port = sink.getsockname()[1]
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "sim", "--api", f"udpout://127.0.0.1:{port}", "--gcs", "none", *args],
            cwd=str(ROOT), capture_output=True, text=True, timeout=timeout, check=False,
        )
    finally:
        sink.close()
    for line in proc.stderr.splitlines():
        if line.startswith("emulator: stats "):
            return json.loads(line[len("emulator: stats "):])
    raise RuntimeError(f"emulator gave no stats (exit {proc.returncode}): {proc.stderr[-2000:]}")


def emulator_benchmarks(real_time_s: float = 5.0, max_speed_sim_s: float = 20.0) -> dict[str, float]:
    """``{"emulator_cpu_share": ..., "emulator_max_speedup": ..., "emulator_cpu_s_per_sim_s": ...}`` (see the
    module docstring)."""
    rt = run_emulator_for_stats("--speedup", "1", "--physics-hz", "1000", "--rate", "api:ATTITUDE=250",
                                "--duration", str(real_time_s))
    fast = run_emulator_for_stats("--speedup", "max", "--duration", str(max_speed_sim_s))
    return {
        "emulator_cpu_share": rt["cpu_s"] / rt["wall_s"],
        "emulator_max_speedup": fast["t"] / fast["wall_s"],
        "emulator_cpu_s_per_sim_s": fast["cpu_s"] / fast["t"],
    }


if __name__ == "__main__":
    print(json.dumps(emulator_benchmarks()))
