"""Loop benchmark against the emulator at 1x real time: `main(emit)` prints the loop_* lines of `make bench`.

For each rate (250 Hz, 1 kHz) the app flies ``--task hover`` for ``seconds`` of hover in its own process, and its
summary gives: achieved rate (vehicle clock), missed cycles (ATTITUDE samples with no setpoint sent before the
next one), ATTITUDE arrival → setpoint sent latency percentiles, and the app's CPU share (process CPU time /
wall time) and its process CPU per control cycle (``app_cpu_us_per_cycle_<rate>``, from the first cycle to the
last, the CSV and the .tlog written as in any flight; docs/cpu.md), with two counts that do not move with the
machine's load: the messages the app received per control cycle in the second half of the flight (its .tlog: every
frame not its own, per ATTITUDE; the emulator sends one message per datagram, as PX4 does, so also the datagrams
it is woken for) and its voluntary context switches per cycle (each a sleep of its event loop and the wake that
ends it). Hook it into bench/run.py with a ``bench/loop.py`` holding ``from tests.e2e.bench_loop import main``.
"""

from __future__ import annotations

import asyncio
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from tests.e2e.harness import fly_subprocess, start_emulator, start_vehicle  # noqa: E402


async def _one(rate: int, seconds: float) -> dict:
    # the emulator's estimate (ATTITUDE) updates at its autopilot-loop rate: at least the loop rate asked for. At
    # 1 kHz the clean world (--ideal): the realistic one's telemetry jitter (PX4-like: up to 2 ms after the slot)
    # bunches a 1 ms stream, and ATTITUDE's millisecond stamps then repeat (measured: 766 Hz of distinct stamps);
    # the figure is the app's loop, not the link's
    emu_args = ["--speedup", "1"] + (["--ideal", "--physics-hz", "2000", "--rate-loop-hz", "1000"] if rate > 500
                                     else [])
    with tempfile.TemporaryDirectory() as d:
        async with start_emulator(*emu_args) as emu:
            code, summary, err = await fly_subprocess(
                ["--connect", emu.api_url, "--task", "hover", "--arm", "--rate", str(rate), "--duration",
                 str(seconds)], Path(d), timeout=seconds + 120.0)
        tlogs = sorted(Path(d).glob("*.tlog"))
        if summary and tlogs:
            summary["messages_per_cycle"] = messages_per_cycle(tlogs[0])
    if not summary:
        raise RuntimeError(f"loop bench at {rate} Hz wrote no summary (exit {code}): {err[-1000:]}")
    summary["exit_code"] = code
    return summary


def messages_per_cycle(tlog: Path, app_component: int = 191) -> float | None:
    """Frames received (every frame in ``tlog`` whose source component is not the app's) per ATTITUDE received, over
    the second half (in the .tlog's time) of the received frames: the steady flight, after the app's start-up
    requests and the stop of the streams it does not read. Read with pymavlink's .tlog reader; None when fewer
    than two ATTITUDEs fall in that half."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog), dialect="common", robust_parsing=True)
    stamps: list[tuple[float, bool]] = []
    while True:
        m = log.recv_msg()
        if m is None:
            break
        if m.get_type() == "BAD_DATA" or m.get_srcComponent() == app_component:
            continue
        stamps.append((float(getattr(m, "_timestamp", 0.0)), m.get_type() == "ATTITUDE"))
    log.close()
    if not stamps:
        return None
    half = 0.5 * (stamps[0][0] + stamps[-1][0])
    late = [att for ts, att in stamps if ts >= half]
    cycles = sum(late)
    return len(late) / cycles if cycles >= 2 else None


async def _lockstep_hover(seconds: float) -> dict:
    """The summary of a hover of ``seconds`` in lockstep at full speed."""
    with tempfile.TemporaryDirectory() as d:
        async with start_vehicle() as emu:
            code, summary, err = await fly_subprocess(
                ["--connect", emu.api_url, "--task", "hover", "--arm", "--duration", str(seconds)], Path(d),
                timeout=seconds + 120.0)
    if not summary or code != 0:
        raise RuntimeError(f"lockstep hover exited {code}: {summary.get('exit_reason') if summary else err[-1000:]}")
    return summary


def lockstep_speedup(emit: Callable[[str, float, str], None], seconds: float = 30.0) -> None:
    """``emulator_lockstep_speedup``: simulated seconds per wall second of a lockstep hover, app and emulator
    included (the app's cycles on the vehicle clock against the same cycles on the wall clock)."""
    s = asyncio.run(_lockstep_hover(seconds))
    emit("emulator_lockstep_speedup", s["loop_rate_hz_wall"] / s["loop_rate_hz_vehicle"], "x")


def main(emit: Callable[[str, float, str], None], seconds: float = 60.0) -> None:
    """Emit the loop_* figures (a missing figure is emitted as nan)."""
    lockstep_speedup(emit)
    for rate in (250, 1000):
        s = asyncio.run(_one(rate, seconds))
        emit(f"loop_{rate}_achieved_hz", s["loop_rate_hz_vehicle"], "Hz")
        emit(f"loop_{rate}_missed", s["missed_cycles"], "cycles")
        emit(f"loop_{rate}_p50_ms", s["latency_ms_p50"], "ms")
        emit(f"loop_{rate}_p99_ms", s["latency_ms_p99"], "ms")
        emit(f"loop_{rate}_cpu_share", s["cpu_share"], "")
        # process CPU [s] / wall [s] over the cycles, times wall [s] per cycle: CPU per cycle, logging included
        emit(f"app_cpu_us_per_cycle_{rate}", 1e6 * s["cpu_share"] / s["loop_rate_hz_wall"], "us")
        # 1 when the flight ran its full duration; 0 when a failsafe (e.g. a starved emulator) cut it short
        emit(f"loop_{rate}_completed", 1.0 if s["exit_code"] == 0 else 0.0, "")
        emit(f"loop_{rate}_cycles", s["cycles"], "cycles")
        # load-free counts beside the CPU figure: what the app is woken for, and how often it sleeps and wakes
        mpc = s.get("messages_per_cycle")
        emit(f"loop_{rate}_messages_per_cycle", float("nan") if mpc is None else mpc, "")
        cs = s.get("context_switches") or {}
        emit(f"loop_{rate}_wakes_per_cycle", cs.get("voluntary_per_cycle", float("nan")), "")
        if s["exit_code"] != 0:
            print(f"# loop_{rate}: {s.get('exit_reason')}", flush=True)


if __name__ == "__main__":
    def _emit(name: str, value: float, unit: str) -> None:
        print(f"{name}: {float('nan') if value is None else value:.4g} {unit}", flush=True)

    main(_emit, float(sys.argv[1]) if len(sys.argv) > 1 else 60.0)
