"""What consumes the control cycle's records: the CSV, the run's statistics, the live status line, messages.

:class:`FlightRecorder` is the one sink of a flight: :meth:`FlightRecorder.record` takes each
:class:`~offboard.records.record.CycleRecord` once its setpoint has left. The live status line is drawn only on a
terminal; piped output and logs get the messages as plain lines.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import IO, Any

from offboard.physics.rotations import Vec3, wrap_angle
from offboard.records.energy import EnergyError, port_energy_csv
from offboard.records.log import RunStats, StepLog, status_line
from offboard.records.record import CycleRecord

__all__ = ["FlightRecorder"]


class FlightRecorder:
    """The CSV, :class:`RunStats`, the status line and the messages of one flight.

    Parameters
    ----------
    out : text stream
        Messages and the status line.
    status : bool
        Draw the live status line (``--no-status`` clears it); only when ``out`` is a terminal.
    rate_hz : float
        The loop rate [Hz] (each cycle in contact counts 1 / rate_hz of contact time).
    """

    def __init__(self, out: IO[str], status: bool, rate_hz: float) -> None:
        self.out = out
        isatty = getattr(out, "isatty", None)
        self.live = bool(status) and bool(isatty and isatty())
        self.period = 1.0 / float(rate_hz)
        self.stats = RunStats()
        self.csv: StepLog | None = None
        self.last: CycleRecord | None = None
        self.steps = 0  # control steps recorded (one CSV row each): the summary's control_steps
        self._status_t = 0.0
        self._status_shown = False
        self._obs_err: tuple[list[float], list[float]] = ([], [])

    def open_csv(self, path: Path) -> None:
        self.csv = StepLog(path)
        self.stats.extra["csv"] = str(path)

    def say(self, text: str) -> None:
        """A message for the user (and the summary)."""
        self.stats.messages.append(text)
        if self._status_shown:
            print("", file=self.out)
            self._status_shown = False
        print(f"offboard: {text}", file=self.out, flush=True)

    def record(self, rec: CycleRecord, task: Any, truth: Vec3 | None) -> None:
        """One cycle's record, after its setpoint left: figures, contact, CSV row."""
        st = self.stats
        if rec.saturated:
            st.saturated += 1
        err = math.dist(rec.position, rec.target)
        if rec.hover_reached and task is not None and task.hover_figures:
            truth_err = math.dist(truth, rec.target) if truth is not None else None
            st.hover_error(err, wrap_angle(rec.euler[2] - rec.attitude_sp[2]), truth_err)
            st.hover_estimate(rec.position, rec.velocity, truth)
        if self.last is None or self.last.phase != rec.phase:
            st.extra.setdefault("phases", []).append([round(rec.t, 4), rec.phase])
        if rec.in_contact:
            st.contact_time += self.period
            if rec.observer is not None and rec.observer[7] and rec.sensor is not None:
                o = rec.observer
                self._obs_err[0].append(math.dist(o[0:3], rec.sensor[0]))
                self._obs_err[1].append(math.dist(o[3:6], rec.sensor[1]))
        if rec.contact_force is not None:
            st.max_contact_force = max(st.max_contact_force, rec.contact_force)
        self.last = rec
        self.steps += 1
        if self.csv is not None:
            self.csv.write_line(rec.csv_line())

    def status(self, now: float, mode: str, phase: str) -> None:
        """The live status line, twice a second of vehicle time (terminal only)."""
        if not self.live or now - self._status_t < 0.5:
            return
        self._status_t = now
        rec = self.last
        line = status_line(self.stats.loop_rate_vehicle(), rec.latency_ms if rec else None, mode,
                           rec.phase if rec else phase, rec.hamiltonian if rec else None,
                           math.dist(rec.position, rec.target) if rec else None)
        print(f"\r{line}", end="", file=self.out, flush=True)
        self._status_shown = True

    def end_status(self, opened: bool) -> None:
        if self._status_shown:
            print("", file=self.out)
            self._status_shown = False

    def task_figures(self, task: Any) -> None:
        """The slide's figures (length slid, fastest slide speed)."""
        if task is not None and getattr(task, "name", "") == "slide":
            self.stats.slide_length = task.slid
            self.stats.max_slide_speed = task.max_slide_speed_seen

    def observer_figures(self, w: Any, bandwidth: float, bandwidth_torque: float) -> None:
        """The observer's summary: calibration, bias, error against the FT sensor in contact."""
        ef, et = self._obs_err
        if w.bias is not None:
            self.stats.extra["observer_bias"] = w.bias
        self.stats.extra["observer"] = {
            "bandwidth_rad_s": bandwidth,
            "bandwidth_torque_rad_s": bandwidth_torque,
            "calibration": w.calibration,
            "contact_samples_vs_sensor": len(ef),
            "force_error_n_rms": math.sqrt(sum(v * v for v in ef) / len(ef)) if ef else None,
            "force_error_n_max": max(ef) if ef else None,
            "torque_error_nm_rms": math.sqrt(sum(v * v for v in et) / len(et)) if et else None,
            "torque_error_nm_max": max(et) if et else None,
        }

    def close(self) -> None:
        """Close the CSV; the summary's ``control_steps`` (the CSV's rows: the cycles that ran the law, not the
        neutral ones on the ground); with contact, the port energy (max ∫P_ext over 2 s windows in contact)."""
        self.stats.extra["control_steps"] = self.steps
        if self.csv is None:
            return
        self.csv.close()
        if self.stats.contact_time > 0.0:
            try:
                self.stats.extra["port_energy"] = port_energy_csv(self.csv.path).as_dict()
            except (EnergyError, OSError) as exc:
                self.say(f"warning: port energy not computed: {exc}")
        self.csv = None
