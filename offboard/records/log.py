"""Flight records: the .tlog of all MAVLink traffic, the CSV of the controller per step, the run summary.

* :class:`TlogWriter` writes the format of MAVProxy / QGroundControl telemetry logs that pymavlink's
  ``mavutil.mavlink_connection(path)`` and its tools (mavlogdump.py …) read: for every frame, an 8-byte big-endian
  timestamp in µs (Unix time) followed by the raw MAVLink frame; frames sent and received alike.
* :class:`StepLog` writes one CSV row per control step (:data:`CSV_COLUMNS`): state, z, η*, ρ, τ̄, setpoints,
  H_d and port powers, saturation, loop latency, and (last) the wrench observer's estimate beside the FT sensor.

Both write in blocks: what a flight logs is kept in memory and written to the file (and flushed to the OS) once
:data:`FLUSH_S` of local time has passed since the last write, or :data:`BLOCK_ITEMS` rows / frames are waiting,
and at :meth:`~StepLog.close`. A crash of the app that still runs Python (an exception, Ctrl-C, SIGTERM: the
supervisor closes its sinks) loses nothing; a process killed outright (SIGKILL, the OOM killer) loses at most the
last second of rows and frames, and a power cut also what the OS had not yet put on the disk. CSV cells are
formatted as :mod:`csv` would (floats ``%.6g``, ``\r\n`` line ends, a cell with a comma, quote or line break
quoted), by one ``str.join`` per row; the files are byte for byte what row-by-row writing gave.
* :class:`RunStats` accumulates the run's figures; :meth:`RunStats.summary` is what ``--summary-json`` writes.
* :func:`status_line` is the one-line live status (rate, latency, mode, energy).
"""

from __future__ import annotations

import csv
import io
import json
import math
import struct
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np

try:
    import resource
except ImportError:  # not on POSIX: no context-switch counts
    resource = None  # type: ignore[assignment]

from offboard.records.record import CSV_COLUMNS

__all__ = ["CSV_COLUMNS", "RunStats", "StepLog", "TlogWriter", "status_line"]

_TS = struct.Struct(">Q")
FLUSH_S = 1.0  # s of local time between two block writes of a log, at most (while it is written to)
BLOCK_ITEMS = 1024  # rows / frames waiting that make a block write sooner
CPU_EVERY = 64  # RunStats reads the process's CPU time every this many control cycles

# the CSV's columns are the control cycle's record (offboard/records/record.py): one definition


def _switches() -> tuple[int, int] | None:
    """The process's (voluntary, involuntary) context switches so far; None where the OS does not count them.

    A voluntary switch is the process giving up the CPU to wait (the event loop's epoll with nothing to read):
    each is a sleep, and the wake that ends it, so per control cycle it counts the wakes."""
    if resource is None:
        return None
    ru = resource.getrusage(resource.RUSAGE_SELF)
    return int(ru.ru_nvcsw), int(ru.ru_nivcsw)


class TlogWriter:
    """Append MAVLink frames with µs timestamps to a .tlog file.

    Parameters
    ----------
    path : str or Path
        File to create (parent directories are made).
    wall_clock : callable
        Unix time [s] for the timestamps.
    """

    def __init__(self, path: str | Path, wall_clock: Any = time.time, local_clock: Any = time.monotonic) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh: IO[bytes] | None = self.path.open("wb")
        self._clock = wall_clock
        self._local = local_clock
        self._block: list[bytes] = []
        self._due = local_clock() + FLUSH_S
        self.frames = 0

    def write(self, frame: bytes, local: float | None = None) -> None:
        """Record one frame (sent or received); ``local``: the local clock [s] read just now by the caller (the time
        a received message is handled), else read here, for the block write's due time."""
        if self._fh is None or not frame:
            return
        block = self._block
        block.append(_TS.pack(int(self._clock() * 1e6)))
        block.append(frame)
        self.frames += 1
        if len(block) >= 2 * BLOCK_ITEMS or (self._local() if local is None else local) >= self._due:
            self.flush()

    def flush(self) -> None:
        """Write what waits and hand it to the OS."""
        if self._fh is None:
            return
        if self._block:
            self._fh.write(b"".join(self._block))
            self._block.clear()
        self._fh.flush()
        self._due = self._local() + FLUSH_S

    def close(self) -> None:
        if self._fh is not None:
            self.flush()
            self._fh.close()
            self._fh = None


def _csv_line(row: Sequence[Any]) -> str:
    """One CSV line as :func:`csv.writer` writes it (QUOTE_MINIMAL, ``\r\n``), floats as ``%.6g``."""
    # "%.6g" % v: the same text as f"{v:.6g}", 10 % faster (measured, 62 cells: 9.0 µs against 10.3 µs)
    cells = ["%.6g" % v if isinstance(v, float) else "" if v is None else str(v) for v in row]  # noqa: UP031
    line = ",".join(cells)
    if len(cells) < 2 or line.count(",") != len(cells) - 1 or '"' in line or "\n" in line or "\r" in line:
        buf = io.StringIO()  # a cell that needs quoting: csv's own rules
        csv.writer(buf).writerow(cells)
        return buf.getvalue()
    return line + "\r\n"


class StepLog:
    """CSV of the controller's internals, one row per control step (columns: :data:`CSV_COLUMNS`), written in
    blocks (module docstring).

    Parameters
    ----------
    path : str or Path
        File to create (parent directories are made).
    local_clock : callable
        Local monotonic clock [s] that times the block writes.
    """

    def __init__(self, path: str | Path, local_clock: Any = time.monotonic) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh: IO[str] | None = self.path.open("w", newline="")
        self._local = local_clock
        self._block: list[str] = [_csv_line(CSV_COLUMNS)]
        self._due = local_clock() + FLUSH_S
        self.rows = 0

    def write(self, row: Sequence[Any]) -> None:
        """One row of cells (:data:`CSV_COLUMNS`), formatted here."""
        self.write_line(_csv_line(row))

    def write_line(self, line: str) -> None:
        """One row already formatted as :func:`csv.writer` would (``\\r\\n`` ended), e.g.
        :meth:`~offboard.records.record.CycleRecord.csv_line`."""
        if self._fh is None:
            return
        block = self._block
        block.append(line)
        self.rows += 1
        if len(block) >= BLOCK_ITEMS or self._local() >= self._due:
            self.flush()

    def flush(self) -> None:
        """Write the rows that wait and hand them to the OS."""
        if self._fh is None:
            return
        if self._block:
            self._fh.write("".join(self._block))
            self._block.clear()
        self._fh.flush()
        self._due = self._local() + FLUSH_S

    def close(self) -> None:
        if self._fh is not None:
            self.flush()
            self._fh.close()
            self._fh = None


def _pct(values: Sequence[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if len(values) else None


@dataclass
class RunStats:
    """Figures of one run, accumulated per control step.

    Position errors are taken only while the task holds its hover point (``hover_reached``), against the
    estimate the app sees and, when the emulator reports it, against the truth.
    """

    cycles: int = 0
    sent: int = 0
    neutral: int = 0
    missed: int = 0
    latencies_ms: list[float] = field(default_factory=list)
    pos_err: list[float] = field(default_factory=list)
    truth_err: list[float] = field(default_factory=list)
    yaw_err: list[float] = field(default_factory=list)
    t_first: float | None = None
    t_last: float | None = None
    local_first: float | None = None
    local_last: float | None = None
    saturated: int = 0
    contact_time: float = 0.0
    max_contact_force: float = 0.0
    slide_length: float = 0.0
    max_slide_speed: float = 0.0
    max_tilt: float = 0.0
    exit_reason: str = ""
    messages: list[str] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)
    cpu_first: float | None = None
    cpu_last: float | None = None
    cpu_local_last: float | None = None  # local time [s] of the cycle at which cpu_last was read
    cpu_cycles_last: int = 0  # cycles counted at the read of cpu_last
    switches_first: tuple[int, int] | None = None  # (voluntary, involuntary) context switches at cpu_first
    switches_last: tuple[int, int] | None = None  # ... and at cpu_last
    held_up: int = 0
    held_up_max_ms: float = 0.0
    est_pos: list[tuple[float, ...]] = field(default_factory=list)
    est_vel: list[tuple[float, ...]] = field(default_factory=list)
    est_err: list[float] = field(default_factory=list)

    def app_held_up(self, ms: float) -> None:
        """Record that the app itself was held up (descheduled, paused) for about ``ms`` [ms] of local time
        while it waited for telemetry: a staleness deadline found a backlog waiting, or ran that late."""
        self.held_up += 1
        self.held_up_max_ms = max(self.held_up_max_ms, float(ms))

    def loop_rate_vehicle(self) -> float | None:
        """Cycles per second [Hz] on the vehicle clock so far (None before two cycles)."""
        if self.t_first is None or self.t_last is None or self.t_last <= self.t_first:
            return None
        return (self.cycles - 1) / (self.t_last - self.t_first)

    def cycle(self, t: float, local: float) -> None:
        """Count one ATTITUDE-triggered cycle at vehicle time ``t`` and local time ``local`` [s].

        The process's CPU time is read at each of the first :data:`CPU_EVERY` cycles, then every
        :data:`CPU_EVERY` cycles (with the local time of that cycle): one read cost 9 µs on this 2-vCPU VM under
        load (the CPU-time clock is a system call there), and the CPU share is a rate, the same over the span up to
        the last read."""
        self.cycles += 1
        if self.t_first is None:
            self.t_first, self.local_first, self.cpu_first = t, local, time.process_time()
            self.cpu_last, self.cpu_local_last, self.cpu_cycles_last = self.cpu_first, local, 1
            self.switches_first = self.switches_last = _switches()
        elif self.cycles % CPU_EVERY == 0 or self.cycles <= CPU_EVERY:  # every cycle of a short run
            self.cpu_last, self.cpu_local_last, self.cpu_cycles_last = time.process_time(), local, self.cycles
            self.switches_last = _switches()
        self.t_last, self.local_last = t, local

    def context_switches(self) -> dict[str, Any] | None:
        """The process's context switches over the span of ``cpu_share`` (first cycle to the last CPU read):
        voluntary (each a sleep of the event loop and the wake that ends it), involuntary (preempted), and both per
        control cycle of that span; None before two reads or where the OS does not count them."""
        a, b = self.switches_first, self.switches_last
        n = self.cpu_cycles_last - 1
        if a is None or b is None or n <= 0:
            return None
        vol, inv = b[0] - a[0], b[1] - a[1]
        return {"voluntary": vol, "involuntary": inv, "voluntary_per_cycle": round(vol / n, 4),
                "involuntary_per_cycle": round(inv / n, 4)}

    def hover_error(self, err: float, yaw_err: float, truth_err: float | None = None) -> None:
        self.pos_err.append(err)
        self.yaw_err.append(abs(yaw_err))
        if truth_err is not None:
            self.truth_err.append(truth_err)

    def hover_estimate(self, position: Sequence[float], velocity: Sequence[float],
                       truth: Sequence[float] | None = None) -> None:
        """The estimate (world NED: position [m], velocity [m/s]) at one hover sample, and the truth's position."""
        self.est_pos.append(tuple(float(x) for x in position))
        self.est_vel.append(tuple(float(x) for x in velocity))
        if truth is not None:
            self.est_err.append(math.dist(position, truth))

    def estimate_quality(self) -> dict[str, Any] | None:
        """The estimate seen while hovering: its spread (standard deviation per world axis x, y, z of the position
        [m] and velocity [m/s] estimates), its distance from the truth [m] when the truth was known, and the last
        accuracy the autopilot reported (``autopilot_accuracy``, from ESTIMATOR_STATUS; None when not sent)."""
        if len(self.est_pos) < 2:
            return None

        def std(rows: list[tuple[float, ...]]) -> list[float]:
            n = len(rows)
            out = []
            for i in range(3):
                m = sum(r[i] for r in rows) / n
                out.append(round(math.sqrt(sum((r[i] - m) ** 2 for r in rows) / n), 4))
            return out

        q: dict[str, Any] = {"samples": len(self.est_pos), "position_std_m": std(self.est_pos),
                             "velocity_std_m_s": std(self.est_vel)}
        if self.est_err:
            q["truth_distance_max_m"] = round(max(self.est_err), 4)
            q["truth_distance_rms_m"] = round(math.sqrt(sum(x * x for x in self.est_err) / len(self.est_err)), 4)
        q["autopilot_accuracy"] = self.extra.get("autopilot_accuracy")
        return q

    def summary(self) -> dict[str, Any]:
        """The ``--summary-json`` document."""
        span_l = (self.local_last - self.local_first) if self.local_first is not None else 0.0
        cpu = (self.cpu_last - self.cpu_first) if self.cpu_first is not None and self.cpu_last is not None else 0.0
        span_cpu = (self.cpu_local_last - self.local_first) if self.cpu_local_last is not None and \
            self.local_first is not None else 0.0

        def mx(v: list[float]) -> float | None:
            return max(v) if v else None

        def rms(v: list[float]) -> float | None:
            return math.sqrt(sum(x * x for x in v) / len(v)) if v else None

        return {
            "exit_reason": self.exit_reason,
            "cycles": self.cycles,
            "setpoints_sent": self.sent,
        "neutral_setpoints": self.neutral,
            "missed_cycles": self.missed,
            "loop_rate_hz_vehicle": self.loop_rate_vehicle(),
            "loop_rate_hz_wall": (self.cycles - 1) / span_l if span_l > 0 else None,
            "cpu_share": cpu / span_cpu if span_cpu > 0 else None,  # up to the last read (cycle)
            "context_switches": self.context_switches(),  # over the same span
            "latency_ms_p50": _pct(self.latencies_ms, 50),
            "latency_ms_p90": _pct(self.latencies_ms, 90),
            "latency_ms_p99": _pct(self.latencies_ms, 99),
            "latency_ms_max": mx(self.latencies_ms),
            "hover_samples": len(self.pos_err),
            "position_error_max_m": mx(self.pos_err),
            "position_error_rms_m": rms(self.pos_err),
            "truth_error_max_m": mx(self.truth_err),
            "truth_error_rms_m": rms(self.truth_err),
            "yaw_error_max_deg": math.degrees(mx(self.yaw_err)) if self.yaw_err else None,
            "estimate_quality": self.estimate_quality(),
            "saturated_cycles": self.saturated,
            "max_tilt_deg": math.degrees(self.max_tilt),
            "contact_time_s": self.contact_time,
            "max_contact_force_n": self.max_contact_force,
            "slide_length_m": self.slide_length,
            "max_slide_speed_mps": self.max_slide_speed,
            "app_held_up": {"count": self.held_up, "max_ms": round(self.held_up_max_ms, 2)},
            "messages": self.messages[-20:],
            **self.extra,
        }

    def write_json(self, path: str | Path) -> None:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(self.summary(), indent=2, default=float) + "\n")


def status_line(rate_hz: float | None, latency_ms: float | None, mode: str, phase: str, energy: float | None,
                err: float | None) -> str:
    """One line: loop rate, latency, autopilot mode, task phase, H_d, position error."""
    def f(v: float | None, fmt: str) -> str:
        return "-" if v is None or not math.isfinite(v) else format(v, fmt)

    return (f"rate {f(rate_hz, '6.1f')} Hz | lat {f(latency_ms, '5.2f')} ms | {mode:<12s} | {phase:<9s} | "
            f"H_d {f(energy, '8.2f')} J | err {f(err, '5.2f')} m")
