"""offboard.records.log: RunStats (the summary's loop rate and the app's pauses); the CSV and the .tlog written in
blocks, byte for byte what row-by-row writing gave."""

from __future__ import annotations

import csv
import io
import struct
import time

import numpy as np
import pytest

from offboard.records import log
from offboard.records.log import CPU_EVERY, CSV_COLUMNS, FLUSH_S, RunStats, StepLog, TlogWriter


def test_loop_rate_on_the_vehicle_clock():
    s = RunStats()
    assert s.loop_rate_vehicle() is None and s.summary()["loop_rate_hz_vehicle"] is None
    s.cycle(10.0, 100.0)
    assert s.loop_rate_vehicle() is None  # one cycle: no rate yet
    for k in range(1, 251):
        s.cycle(10.0 + k * 0.004, 100.0 + k * 0.002)  # a vehicle emulated at 2x
    assert s.loop_rate_vehicle() == pytest.approx(250.0)
    assert s.summary()["loop_rate_hz_vehicle"] == pytest.approx(250.0)
    assert s.summary()["loop_rate_hz_wall"] == pytest.approx(500.0)


def test_cpu_share_is_read_every_cpu_every_cycles(monkeypatch):
    """The CPU-time clock is read at each of the first CPU_EVERY cycles, then every CPU_EVERY: the share is the CPU
    over the local span up to the last read."""
    cpu = iter(float(k) * 1e-4 for k in range(10_000))  # each read 0.1 ms later in CPU time
    reads = []

    def process_time() -> float:
        reads.append(1)
        return next(cpu)

    monkeypatch.setattr(log.time, "process_time", process_time)
    s = RunStats()
    for k in range(1000):
        s.cycle(k * 0.004, 10.0 + k * 0.004)
    assert len(reads) == CPU_EVERY + (1000 - CPU_EVERY) // CPU_EVERY
    last_read = 1000 // CPU_EVERY * CPU_EVERY  # the cycle count of the last read: cycle index last_read - 1
    assert s.summary()["cpu_share"] == pytest.approx((len(reads) - 1) * 1e-4 / ((last_read - 1) * 0.004))
    short = RunStats()
    for k in range(3):
        short.cycle(k * 0.004, k * 0.004)
    assert short.summary()["cpu_share"] is not None


def test_app_held_up_counts_and_keeps_the_longest():
    s = RunStats()
    assert s.summary()["app_held_up"] == {"count": 0, "max_ms": 0.0}
    for ms in (120.4, 30.0, 151.234):
        s.app_held_up(ms)
    assert s.summary()["app_held_up"] == {"count": 3, "max_ms": 151.23}


# ------------------------------------------------------------------ block writes of the CSV and the .tlog
class _Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _csv_module_text(rows) -> str:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(CSV_COLUMNS)
    for r in rows:
        w.writerow([f"{v:.6g}" if isinstance(v, float) else v for v in r])
    return buf.getvalue()


def test_the_csv_is_byte_for_byte_what_the_csv_module_writes(tmp_path):
    rows = [[0.004 * k, "hover", 1.0 / 3.0, -0.0, float("nan"), float("inf"), 1e-300, np.float64(2.0 / 3.0), 7,
             True, None, "", "a,b", 'say "x"', "two\nlines"] for k in range(300)]
    log = StepLog(tmp_path / "f.csv")
    for r in rows:
        log.write(r)
    log.close()
    assert (tmp_path / "f.csv").read_bytes() == _csv_module_text(rows).encode()
    assert log.rows == 300


def test_the_csv_is_written_once_a_second_and_at_close(tmp_path):
    clock = _Clock()
    path = tmp_path / "f.csv"
    log = StepLog(path, local_clock=clock)
    for k in range(10):
        clock.t = 0.09 * k
        log.write([float(k), "hover"])
    assert path.read_bytes() == b""  # 0.81 s: nothing written yet
    clock.t = FLUSH_S
    log.write([10.0, "hover"])
    assert path.read_bytes().count(b"\r\n") == 12  # header and 11 rows, handed to the OS
    log.write([11.0, "hover"])
    log.close()
    assert path.read_bytes().count(b"\r\n") == 13
    log.write([12.0, "hover"])  # after close: ignored
    assert path.read_bytes().count(b"\r\n") == 13


def test_the_tlog_is_written_in_blocks_with_each_frame_stamped(tmp_path):
    clock = _Clock()
    path = tmp_path / "f.tlog"
    tl = TlogWriter(path, wall_clock=lambda: 1.7e9 + clock.t, local_clock=clock)
    frames = [bytes([0xFD, k]) * 10 for k in range(5)]
    for k, f in enumerate(frames):
        clock.t = 0.1 * k
        tl.write(f)
    assert path.read_bytes() == b""
    tl.close()
    data = path.read_bytes()
    want = b"".join(struct.pack(">Q", int((1.7e9 + 0.1 * k) * 1e6)) + f for k, f in enumerate(frames))
    assert data == want and tl.frames == 5


def test_context_switches_count_the_sleeps_between_the_cpu_reads():
    """RunStats.context_switches: the process's voluntary switches over the span of cpu_share, per cycle; a cycle
    that sleeps between two CPU reads counts at least one."""
    s = RunStats()
    assert s.context_switches() is None
    for k in range(5):
        s.cycle(0.004 * k, 0.004 * k)
        time.sleep(0.002)  # a wait on epoll, as the event loop's between two cycles
    cs = s.summary()["context_switches"]
    assert cs is not None and cs["voluntary"] >= 4 and cs["involuntary"] >= 0
    assert cs["voluntary_per_cycle"] == pytest.approx(cs["voluntary"] / 4, abs=1e-4)
