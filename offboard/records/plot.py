"""``offboard plot``: a flight's CSV (and its .tlog, when there is one) as one PNG.

Usage::

    offboard plot out/flight-20261214-174553.csv                   # -> out/flight-20261214-174553.png
    offboard plot LOG.csv --tlog other.tlog --out fig.png --title "slide, k_wall 2000 N/m"

The CSV is the app's per-step log (:class:`offboard.records.log.StepLog`, ``flight-STAMP.csv`` in ``--log-dir``);
the .tlog beside it (same stem) is read when present. The panels are listed in :func:`build_figure`. Exit codes: 0
written, 2 refused (missing or unreadable file, empty CSV, wrong columns, matplotlib missing); matplotlib is the
optional extra ``plot`` (Agg backend only, no display needed).
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from offboard.records.energy import EnergyError, window_series
from offboard.records.log import CSV_COLUMNS

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

__all__ = [
    "INSTALL_HINT",
    "FlightLog",
    "ModeChange",
    "PlotError",
    "TlogData",
    "build_figure",
    "main",
    "panel_titles",
    "parser",
    "plot_flight",
    "read_flight_csv",
    "read_tlog",
]

INSTALL_HINT = "pip install 'idapbc-offboard[plot]'"
MAV_AUTOPILOT_INVALID = 8
MAV_TYPE_GCS = 6
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_MODE_FLAG_SAFETY_ARMED = 128
_TEXT_COLUMNS = frozenset({"phase"})
_SETPOINT_NAMES = {
    "SET_ATTITUDE_TARGET": ("roll rate [rad/s]", "pitch rate [rad/s]", "yaw rate [rad/s]", "thrust [0..1]"),
    "SET_ACTUATOR_CONTROL_TARGET": ("roll [-1..1]", "pitch [-1..1]", "yaw [-1..1]", "thrust [0..1]"),
}


class PlotError(Exception):
    """A log that cannot be plotted (missing, empty, wrong columns, unreadable); the message says why."""


# ---------------------------------------------------------------------------------------------------- the CSV
@dataclass
class FlightLog:
    """The per-step CSV of one flight.

    Attributes
    ----------
    path : Path
        The CSV file.
    columns : dict of str to ndarray
        Every numeric column of :data:`offboard.records.log.CSV_COLUMNS` (and any extra one) as a float array, one
        value per control step, in the CSV's units (SI: m, m/s, rad, rad/s, N, N m, J, W; ``latency_ms`` in ms).
    phase : list of str
        The task phase of each step.
    skipped : int
        Incomplete rows left out (a log cut short by a crash ends with one).
    """

    path: Path
    columns: dict[str, np.ndarray]
    phase: list[str]
    skipped: int = 0

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    @property
    def t(self) -> np.ndarray:
        """Vehicle time of each step [s] (the autopilot's ``time_boot_ms`` of the ATTITUDE that triggered it)."""
        return self.columns["t"]

    def __len__(self) -> int:
        return len(self.phase)

    @property
    def had_contact(self) -> bool:
        """True when a step was flagged ``in_contact`` or had a non-zero external wrench f_e / τ_e."""
        wrench = np.column_stack([self[c] for c in ("f_ex", "f_ey", "f_ez", "t_ex", "t_ey", "t_ez")])
        return bool(np.nansum(self["in_contact"]) > 0 or np.any(np.nan_to_num(wrench) != 0.0))

    @property
    def has_observer(self) -> bool:
        """True when the observer's estimate was logged (``obs_*`` cells filled: ``--wrench observer``)."""
        return bool(np.any(np.isfinite(self["obs_fx"])))

    @property
    def has_sensor(self) -> bool:
        """True when the FT sensor's reading was logged (``ft_*`` cells filled)."""
        return bool(np.any(np.isfinite(self["ft_fx"])))

    def phase_changes(self) -> list[tuple[float, str]]:
        """(vehicle time [s], phase) of the first step and of every step whose phase differs from the last."""
        out: list[tuple[float, str]] = []
        for ti, ph in zip(self.t, self.phase, strict=True):
            if not out or out[-1][1] != ph:
                out.append((float(ti), ph))
        return out


def read_flight_csv(path: str | Path) -> FlightLog:
    """Read a flight's per-step CSV (columns :data:`offboard.records.log.CSV_COLUMNS`).

    Parameters
    ----------
    path : str or Path
        The CSV written by :class:`offboard.records.log.StepLog`.

    Returns
    -------
    FlightLog
        The columns as float arrays (empty cells and ``nan`` as NaN).

    Raises
    ------
    PlotError
        The file is missing or empty, lacks columns of :data:`~offboard.records.log.CSV_COLUMNS`, has no complete row,
        or has a non-numeric value in a numeric column.
    """
    p = Path(path)
    if not p.is_file():
        raise PlotError(f"{p}: no such file")
    try:
        with p.open(newline="") as fh:
            reader = csv.reader(fh)
            header = _csv_header(p, next(reader, None))
            values, phase, skipped = _csv_rows(p, reader, header)
    except UnicodeDecodeError as exc:
        raise PlotError(f"{p}: not a text CSV ({exc.reason})") from None
    except csv.Error as exc:
        raise PlotError(f"{p}: not a readable CSV ({exc})") from None
    if not phase:
        raise PlotError(f"{p}: the CSV has a header but no complete row (the flight never reached a control step)")
    return FlightLog(p, {c: np.asarray(v, dtype=float) for c, v in values.items()}, phase, skipped)


def _csv_header(p: Path, header: list[str] | None) -> list[str]:
    """The stripped column names; PlotError when there are none or some of ``CSV_COLUMNS`` are missing."""
    if header is None or not any(h.strip() for h in header):
        raise PlotError(f"{p}: the file is empty (no header, no rows)")
    header = [h.strip() for h in header]
    missing = [c for c in CSV_COLUMNS if c not in header]
    if missing:
        shown = ", ".join(missing[:8]) + (f" and {len(missing) - 8} more" if len(missing) > 8 else "")
        raise PlotError(f"{p}: not a flight CSV of offboard fly: missing column(s) {shown} "
                        f"(expected the columns of offboard.records.log.CSV_COLUMNS: "
                        f"{', '.join(CSV_COLUMNS[:4])} …)")
    return header


def _csv_rows(p: Path, reader: Any, header: list[str]) -> tuple[dict[str, list[float]], list[str], int]:
    """The numeric columns (empty cells as NaN), the phases and the number of incomplete rows left out.

    Raises
    ------
    PlotError
        A cell of a numeric column is not a number.
    """
    index = {name: i for i, name in enumerate(header)}
    numeric = [c for c in header if c not in _TEXT_COLUMNS]
    values: dict[str, list[float]] = {c: [] for c in numeric}
    phase: list[str] = []
    skipped = 0
    for row in reader:
        if not row:
            continue
        if len(row) < len(header):
            skipped += 1
            continue
        for c in numeric:
            cell = row[index[c]].strip()
            try:
                values[c].append(float(cell) if cell else math.nan)
            except ValueError:
                raise PlotError(f"{p}, line {reader.line_num}: column {c!r} is not a number: "
                                f"{cell!r}") from None
        phase.append(row[index["phase"]].strip())
    return values, phase, skipped


# --------------------------------------------------------------------------------------------------- the .tlog
@dataclass(frozen=True)
class ModeChange:
    """The autopilot's state from one HEARTBEAT on: ``t`` vehicle time [s], ``mode`` name, ``armed``."""

    t: float
    mode: str
    armed: bool

    @property
    def label(self) -> str:
        return f"{self.mode} {'armed' if self.armed else 'disarmed'}"


@dataclass
class TlogData:
    """What the autopilot reported in a .tlog, on the vehicle clock.

    Attributes
    ----------
    path : Path
        The .tlog file.
    frames : int
        MAVLink messages decoded.
    modes : list of ModeChange
        The autopilot's first HEARTBEAT state and every change of mode or arming after it.
    motor_source : str or None
        ``"SERVO_OUTPUT_RAW"`` (values in µs), ``"ACTUATOR_OUTPUT_STATUS"`` (values as reported), or None.
    motor_t : ndarray
        Vehicle time [s] of each motor output sample.
    motor : ndarray, shape (n, k)
        The k motor outputs that were non-zero at some time.
    motor_labels : list of str
        Their names (``servo1`` …, ``actuator1`` …).
    setpoint_type : str or None
        The setpoint message the app sent (SET_ATTITUDE_TARGET or SET_ACTUATOR_CONTROL_TARGET).
    span : tuple of float or None
        First and last frame on the vehicle clock [s]; None when the .tlog could not be put on it.
    notes : list of str
        Why something is missing (no autopilot heartbeat, no stamped message …).
    """

    path: Path
    frames: int = 0
    modes: list[ModeChange] = field(default_factory=list)
    motor_source: str | None = None
    motor_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    motor: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    motor_labels: list[str] = field(default_factory=list)
    setpoint_type: str | None = None
    span: tuple[float, float] | None = None
    notes: list[str] = field(default_factory=list)


class _ClockMap:
    """Wall-clock stamp of a .tlog frame [s] → vehicle time [s], from (arrival, time_boot_ms) pairs.

    Piecewise linear through the pairs (made non-decreasing, so a reordered datagram does not fold the map),
    extrapolated with the mean rate beyond them.
    """

    def __init__(self, wall: Sequence[float], vehicle: Sequence[float]) -> None:
        w = np.asarray(wall, dtype=float)
        v = np.asarray(vehicle, dtype=float)
        order = np.argsort(w, kind="stable")
        self.wall = w[order]
        self.vehicle = np.maximum.accumulate(v[order])
        span = self.wall[-1] - self.wall[0]
        self.rate = (self.vehicle[-1] - self.vehicle[0]) / span if span > 0 else 1.0

    def __call__(self, wall: np.ndarray | float) -> np.ndarray:
        w = np.asarray(wall, dtype=float)
        out = np.interp(w, self.wall, self.vehicle)
        before, after = w < self.wall[0], w > self.wall[-1]
        out = np.where(before, self.vehicle[0] + (w - self.wall[0]) * self.rate, out)
        return np.where(after, self.vehicle[-1] + (w - self.wall[-1]) * self.rate, out)


def _is_autopilot_heartbeat(msg: Any) -> bool:
    return msg.autopilot != MAV_AUTOPILOT_INVALID and msg.type not in (MAV_TYPE_GCS, MAV_TYPE_ONBOARD_CONTROLLER)


class _TlogScan:
    """What one pass over a .tlog collects, on the wall clock of its frames [s].

    The autopilot is the source of the first autopilot HEARTBEAT; its other messages give the (wall, vehicle)
    clock pairs and the motor outputs. ``mode_string`` names a HEARTBEAT's mode (pymavlink's ``mode_string_v10``).
    """

    def __init__(self, mode_string: Any) -> None:
        self.mode_string = mode_string
        self.frames = 0
        self.ap: tuple[int, int] | None = None
        self.stamps: list[tuple[float, float]] = []  # (wall, vehicle) from the autopilot's time_boot_ms
        self.heartbeats: list[tuple[float, str, bool]] = []  # (wall, mode, armed)
        self.servo: list[tuple[float, list[float]]] = []
        self.actuator: list[tuple[float, list[float]]] = []
        self.walls: list[float] = []
        self.setpoints: dict[str, int] = {}  # setpoint message type -> frames

    def add(self, msg: Any) -> None:
        """Take one decoded message (BAD_DATA is not counted)."""
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        self.frames += 1
        wall = float(getattr(msg, "_timestamp", math.nan))
        self.walls.append(wall)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind in _SETPOINT_NAMES:
            self.setpoints[kind] = self.setpoints.get(kind, 0) + 1
        elif kind == "HEARTBEAT":
            self._heartbeat(msg, wall, src)
        elif self.ap is None or src == self.ap:
            self._autopilot_message(msg, kind, wall)

    def _heartbeat(self, msg: Any, wall: float, src: tuple[int, int]) -> None:
        if not _is_autopilot_heartbeat(msg):
            return
        if self.ap is None:
            self.ap = src
        if src == self.ap:
            armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
            self.heartbeats.append((wall, self.mode_string(msg), armed))

    def _autopilot_message(self, msg: Any, kind: str, wall: float) -> None:
        boot_ms = getattr(msg, "time_boot_ms", None)
        if boot_ms is not None:
            self.stamps.append((wall, boot_ms * 1e-3))
        if kind == "SERVO_OUTPUT_RAW" and getattr(msg, "port", 0) == 0:
            self.servo.append((wall, [float(getattr(msg, f"servo{i}_raw", 0) or 0) for i in range(1, 17)]))
        elif kind == "ACTUATOR_OUTPUT_STATUS":
            active = int(msg.active)
            self.actuator.append((wall, [float(v) if active >> i & 1 else 0.0 for i, v in enumerate(msg.actuator)]))


def read_tlog(path: str | Path) -> TlogData:
    """Read what the autopilot reported from a .tlog (pymavlink's ``mavutil.mavlink_connection``).

    The frames carry wall-clock stamps; they are put on the vehicle clock by interpolating the autopilot's own
    ``time_boot_ms`` stamps (ATTITUDE, LOCAL_POSITION_NED …) against the frames' arrival times.

    Parameters
    ----------
    path : str or Path
        A telemetry log as :class:`offboard.records.log.TlogWriter` writes it (8-byte big-endian µs stamp + frame).

    Returns
    -------
    TlogData
        Mode / arming changes, motor outputs and the setpoint message type, on the vehicle clock [s].

    Raises
    ------
    PlotError
        The file is missing or pymavlink cannot open it.
    """
    p = Path(path)
    if not p.is_file():
        raise PlotError(f"{p}: no such .tlog file")
    from pymavlink import mavutil

    data = TlogData(p)
    try:
        mlog = mavutil.mavlink_connection(str(p))
    except Exception as exc:  # pymavlink raises anything from OSError to its own errors
        raise PlotError(f"{p}: pymavlink cannot open the .tlog ({exc})") from None
    scan = _TlogScan(mavutil.mode_string_v10)
    try:
        while (msg := mlog.recv_msg()) is not None:
            scan.add(msg)
    finally:
        close = getattr(mlog, "close", None)
        if callable(close):
            close()
    data.frames = scan.frames
    _put_on_vehicle_clock(data, scan)
    return data


def _put_on_vehicle_clock(data: TlogData, scan: _TlogScan) -> None:
    """Fill ``data`` from the scan: setpoint type, span, modes and motor outputs on the vehicle clock [s], notes."""
    if scan.setpoints:
        data.setpoint_type = max(scan.setpoints, key=lambda k: scan.setpoints[k])
    if data.frames == 0:
        data.notes.append("no MAVLink frame could be decoded")
        return
    if not scan.heartbeats:
        data.notes.append("no HEARTBEAT of an autopilot (no mode markers)")
    if len(scan.stamps) < 2:
        data.notes.append("no autopilot message stamped with time_boot_ms: cannot put the .tlog on the CSV's clock")
        return
    clock = _ClockMap([s[0] for s in scan.stamps], [s[1] for s in scan.stamps])
    finite = [w for w in scan.walls if math.isfinite(w)]
    if finite:
        data.span = (float(clock(min(finite))), float(clock(max(finite))))
    prev: tuple[str, bool] | None = None
    for wall, mode, armed in scan.heartbeats:
        if (mode, armed) != prev:
            data.modes.append(ModeChange(float(clock(wall)), mode, armed))
            prev = (mode, armed)
    _set_motor_outputs(data, scan, clock)


def _set_motor_outputs(data: TlogData, scan: _TlogScan, clock: _ClockMap) -> None:
    """The motor outputs that were ever non-zero (SERVO_OUTPUT_RAW [µs], else ACTUATOR_OUTPUT_STATUS), or a note."""
    source, samples, prefix = (("SERVO_OUTPUT_RAW", scan.servo, "servo") if scan.servo
                               else ("ACTUATOR_OUTPUT_STATUS", scan.actuator, "actuator"))
    if not samples:
        data.notes.append("no SERVO_OUTPUT_RAW or ACTUATOR_OUTPUT_STATUS (no motor outputs)")
        return
    values = np.array([s[1] for s in samples], dtype=float)
    used = np.flatnonzero(np.any(values != 0.0, axis=0))
    if used.size == 0:
        used = np.arange(min(4, values.shape[1]))
    data.motor_source = source
    data.motor_t = clock(np.array([s[0] for s in samples]))
    data.motor = values[:, used]
    data.motor_labels = [f"{prefix}{i + 1}" for i in used]


# -------------------------------------------------------------------------------------------------- the figure
def _import_matplotlib() -> tuple[Any, Any]:
    """(Figure class, FigureCanvasAgg class); PlotError with the install hint when matplotlib is missing."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise PlotError(f"offboard plot needs matplotlib, the optional extra 'plot': {INSTALL_HINT} ({exc})") from None
    return Figure, FigureCanvasAgg


def _shade(ax: Axes, t: np.ndarray, mask: np.ndarray, color: str, label: str | None) -> None:
    """Shade the vehicle-time spans where ``mask`` holds (full axis height)."""
    m = np.asarray(mask, dtype=bool)
    if m.any():
        ax.fill_between(t, 0.0, 1.0, where=m, step="post", transform=ax.get_xaxis_transform(), color=color,
                        alpha=0.15, linewidth=0.0, label=label)


def _yaw_for_plot(yaw: np.ndarray, att_yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unwrapped yaw, and ψ* moved by whole turns next to it (so the plotted gap is the wrapped yaw error)."""
    good = np.isfinite(yaw)
    unwrapped = yaw.copy()
    unwrapped[good] = np.unwrap(yaw[good])
    err = np.remainder(att_yaw - unwrapped + math.pi, 2 * math.pi) - math.pi
    return unwrapped, unwrapped + err


def _panel(ax: Axes, title: str, ylabel: str, min_span: float) -> None:
    """Title, unit label, grid; the y range at least ``min_span`` (in the panel's unit) so that a flat signal
    (a hover with zero roll, a torque at 1e-16 N m) is drawn flat, not as rounding noise blown up."""
    ax.set_title(title, fontsize=10, loc="left")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    ax.ticklabel_format(axis="y", useOffset=False)
    lo, hi = ax.get_ylim()
    if hi - lo < min_span:
        mid = 0.5 * (lo + hi)
        ax.set_ylim(mid - 0.5 * min_span, mid + 0.5 * min_span)


def _legend(ax: Axes, ncol: int = 4) -> None:
    ax.legend(loc="upper right", fontsize=7, ncol=ncol, framealpha=0.7)


def _timeline(ax: Axes, flight: FlightLog, tlog: TlogData | None, t_end: float) -> None:
    """Task phases (upper row, from the CSV) and autopilot mode / arming (lower row, from the .tlog)."""
    rows: list[tuple[float, list[tuple[float, str]]]] = [(1.0, flight.phase_changes())]
    if tlog is not None and tlog.modes:
        rows.append((0.0, [(m.t, m.label) for m in tlog.modes]))
    palette = [f"C{i}" for i in range(10)]
    for y, segments in rows:
        names: dict[str, int] = {}
        for k, (t0, name) in enumerate(segments):
            t1 = segments[k + 1][0] if k + 1 < len(segments) else t_end
            color = palette[names.setdefault(name, len(names)) % len(palette)]
            ax.broken_barh([(t0, max(t1 - t0, 0.0))], (y - 0.4, 0.8), facecolors=color, alpha=0.35)
            ax.text(0.5 * (t0 + t1), y, name, ha="center", va="center", fontsize=7, clip_on=True)
    ax.set_yticks([y for y, _ in rows], ["task phase" if y else "autopilot" for y, _ in rows])
    ax.set_ylim(-0.6 if len(rows) > 1 else 0.4, 1.6)
    ax.set_title("timeline: task phases (CSV)" + (", autopilot mode and arming (.tlog)" if len(rows) > 1 else ""),
                 fontsize=10, loc="left")


def _port_windows(flight: FlightLog) -> Any:
    """The 2 s windows fully in contact (:func:`offboard.records.energy.window_series`), or None when there is none."""
    try:
        w = window_series({c: flight[c] for c in ("t", "power_ext", "power_z", "dissipation", "hamiltonian",
                                                   "in_contact")})
    except EnergyError:
        return None
    return w if w.t_start.size else None


def build_figure(flight: FlightLog, tlog: TlogData | None = None, title: str | None = None) -> Figure:
    """Draw a flight on one matplotlib Figure (Agg canvas attached; nothing is shown).

    Against the vehicle time [s] of the CSV's ``t`` column, the figure shows:

    * a timeline of the task phases (CSV) and of the autopilot's mode and arming state (the .tlog's HEARTBEATs);
    * position (NED) against the target, attitude η against η*, thrust ρ (and z_ρ), body torque τ̄;
    * energy H_d with its kinetic and potential parts, and the port powers (power_z, power_ext, dissipation);
    * the setpoints sent (sp_0..sp_3, named from the .tlog's SET_ATTITUDE_TARGET / SET_ACTUATOR_CONTROL_TARGET),
      saturated steps shaded, and the loop latency;
    * when there was contact (``in_contact`` or a non-zero external wrench): f_e [N] (world NED) and τ_e [N m]
      (body FRD), contact shaded;
    * with ``--wrench observer`` (the ``obs_*`` columns filled): the observer's estimate f̂_e [N] (world NED) and
      τ̂_e [N m] (body FRD) beside the tool's FT sensor reading moved to the CoG (``ft_*``, when there is one),
      the steps where the estimate was not valid shaded;
    * when some 2 s window lies fully in contact: the port energies ∫P_ext dt and ∫P_z dt [J] over the 2 s window
      ending at each step (:mod:`offboard.records.energy`), with the largest ∫P_ext marked;
    * from the .tlog: the motor outputs the autopilot reported (SERVO_OUTPUT_RAW [µs], else
      ACTUATOR_OUTPUT_STATUS).

    Mode changes and arming are drawn as dashed vertical lines on every panel, task phase changes as dotted ones,
    both named in the timeline's legend (:data:`MODE_LINE`, :data:`PHASE_LINE`); the timeline has its time axis.

    Parameters
    ----------
    flight : FlightLog
        The per-step CSV.
    tlog : TlogData, optional
        What the autopilot reported; adds the mode timeline and markers and the motor-output panel.
    title : str, optional
        The figure's title (default: the CSV's name, its duration [s], steps and contact time [s]).

    Returns
    -------
    matplotlib.figure.Figure
        One axes per panel, each with a title (see :func:`panel_titles`); the time axis is the vehicle time [s].

    Raises
    ------
    PlotError
        matplotlib is not installed.
    """
    Figure, FigureCanvasAgg = _import_matplotlib()
    tl = tlog if tlog is not None and tlog.span is not None else None
    windows = _port_windows(flight) if flight.had_contact else None
    panels = _panel_names(flight, tl, windows)
    n_rows = (len(panels) + 1) // 2
    fig = Figure(figsize=(16.0, 1.6 + 3.0 * n_rows), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    top, axes, bottom = _add_axes(fig, panels)
    t_lo, t_hi = _time_range(flight.t, tl)
    _timeline(top, flight, tl, t_hi)
    for name, ax in axes.items():
        _draw_panel(name, ax, flight, tl, windows)
    _mark_changes(top, axes, bottom, flight, tl)
    top.set_xlim(t_lo, t_hi)
    fig.suptitle(_default_title(flight, tl) if title is None else title, fontsize=12)
    return fig


def _panel_names(f: FlightLog, tl: TlogData | None, windows: Any) -> list[str]:
    """The panels a flight has, in drawing order (two per row)."""
    panels: list[str] = ["position", "attitude", "thrust", "torque", "energy", "power", "setpoints", "latency"]
    if f.had_contact:
        panels += ["force", "ext_torque"]
    if f.has_observer:
        panels += ["obs_force", "obs_torque"]
    if windows is not None:
        panels.append("port_energy")
    if tl is not None and tl.motor_source is not None and tl.motor.size > 0:
        panels.append("motors")
    return panels


def _add_axes(fig: Figure, panels: list[str]) -> tuple[Axes, dict[str, Axes], set[str]]:
    """The timeline axes across the top, one axes per panel two per row (a last one alone spans both columns),
    all sharing the time axis; and the names of the lowest panel of each column (they carry the time label)."""
    n_rows = (len(panels) + 1) // 2
    gs = fig.add_gridspec(1 + n_rows, 2, height_ratios=[0.55] + [1.0] * n_rows)
    top = fig.add_subplot(gs[0, :])
    axes: dict[str, Axes] = {}
    bottom: set[str] = set()
    for k, name in enumerate(panels):
        r, c = divmod(k, 2)
        last_alone = k == len(panels) - 1 and c == 0
        axes[name] = fig.add_subplot(gs[1 + r, :] if last_alone else gs[1 + r, c], sharex=top)
        if k >= len(panels) - 2 and (r == n_rows - 1 or len(panels) % 2 == 0):
            bottom.add(name)
    return top, axes, bottom


def _time_range(t: np.ndarray, tl: TlogData | None) -> tuple[float, float]:
    """The vehicle-time span [s] of the CSV and the .tlog together (at least 1 s wide)."""
    t_lo, t_hi = float(np.nanmin(t)), float(np.nanmax(t))
    if tl is not None and tl.span is not None:
        t_lo, t_hi = min(t_lo, tl.span[0]), max(t_hi, tl.span[1])
    if t_hi <= t_lo:
        t_hi = t_lo + 1.0
    return t_lo, t_hi


def _draw_panel(name: str, ax: Axes, f: FlightLog, tl: TlogData | None, windows: Any) -> None:
    """Draw the panel ``name`` (one of :func:`_panel_names`) on ``ax``."""
    if name in _EXTERNAL:
        _draw_external(ax, f, *_EXTERNAL[name])
    elif name in _OBSERVED:
        _draw_observed(ax, f, *_OBSERVED[name])
    elif name == "setpoints":
        _draw_setpoints(ax, f, tl)
    elif name == "port_energy":
        _draw_port_energy(ax, windows)
    elif name == "motors":
        assert tl is not None
        _draw_motors(ax, tl)
    else:
        _FLIGHT_PANELS[name](ax, f)


def _draw_position(ax: Axes, f: FlightLog) -> None:
    """Position x, y, z [m] (world NED), solid, against the target, dashed."""
    for i, c in enumerate(_XYZ):
        ax.plot(f.t, f[c], color=f"C{i}", lw=1.2, label=c)
        ax.plot(f.t, f[f"target_{c}"], color=f"C{i}", lw=1.0, ls="--", label=f"{c} target")
    _panel(ax, "position (world NED) vs target", "[m]", 0.2)
    _legend(ax, 3)


def _draw_attitude(ax: Axes, f: FlightLog) -> None:
    """Attitude η [deg] (ZYX Euler), solid, against η*, dashed; yaw unwrapped."""
    yaw, att_yaw = _yaw_for_plot(f["yaw"], f["att_yaw"])
    angles = (("φ roll", f["roll"], f["att_roll"]), ("θ pitch", f["pitch"], f["att_pitch"]), ("ψ yaw", yaw, att_yaw))
    for i, (name, meas, ref) in enumerate(angles):
        ax.plot(f.t, np.degrees(meas), color=f"C{i}", lw=1.2, label=name)
        ax.plot(f.t, np.degrees(ref), color=f"C{i}", lw=1.0, ls="--", label=f"{name.split()[0]}*")
    _panel(ax, "attitude η vs desired η* (ZYX Euler)", "[deg]", 2.0)
    _legend(ax, 3)


def _draw_thrust(ax: Axes, f: FlightLog) -> None:
    """Commanded thrust ρ and high-level input z_ρ [N], saturated steps shaded."""
    ax.plot(f.t, f["rho"], color="C0", lw=1.2, label="ρ (commanded thrust)")
    ax.plot(f.t, f["z_rho"], color="C1", lw=1.0, ls="--", label="z_ρ (high-level input)")
    _shade(ax, f.t, f["saturated"] > 0, "C3", "saturated")
    _panel(ax, "thrust ρ", "[N]", 1.0)
    _legend(ax, 3)


def _draw_torque(ax: Axes, f: FlightLog) -> None:
    """Body torque τ̄ [N m] (body FRD)."""
    for i, c in enumerate(_XYZ):
        ax.plot(f.t, f[f"tau_bar_{c}"], color=f"C{i}", lw=1.0, label=f"τ̄_{c}")
    _panel(ax, "body torque τ̄ (body FRD)", "[N m]", 0.02)
    _legend(ax, 3)


def _draw_energy(ax: Axes, f: FlightLog) -> None:
    """Energy H_d [J] of the desired body and its kinetic and potential parts."""
    ax.plot(f.t, f["hamiltonian"], color="k", lw=1.4, label="H_d")
    ax.plot(f.t, f["kinetic"], color="C0", lw=1.0, label="kinetic")
    ax.plot(f.t, f["potential"], color="C1", lw=1.0, label="potential")
    _panel(ax, "energy H_d of the desired body", "[J]", 0.2)
    _legend(ax, 3)


def _draw_power(ax: Axes, f: FlightLog) -> None:
    """Port powers [W]: input port, interaction port, dissipation."""
    ax.plot(f.t, f["power_z"], color="C2", lw=1.0, label="power_z (input port)")
    ax.plot(f.t, f["power_ext"], color="C4", lw=1.0, label="power_ext (interaction port)")
    ax.plot(f.t, f["dissipation"], color="C3", lw=1.0, label="dissipation")
    _panel(ax, "port power (dH_d/dt = power_z + power_ext − dissipation)", "[W]", 0.2)
    _legend(ax, 3)


def _draw_setpoints(ax: Axes, f: FlightLog, tl: TlogData | None) -> None:
    """The setpoints sent (named and in their units [rad/s or normalised] when the .tlog says which message)."""
    t = f.t
    names = _SETPOINT_NAMES.get(tl.setpoint_type or "") if tl is not None else None
    for i in range(4):
        ax.plot(t, f[f"sp_{i}"], color=f"C{i}", lw=1.0, label=names[i] if names else f"sp_{i}")
    _shade(ax, t, f["saturated"] > 0, "C3", "saturated")
    sp_title = f"setpoints sent ({tl.setpoint_type})" if tl is not None and tl.setpoint_type else "setpoints sent"
    _panel(ax, sp_title, "[rad/s, normalised]" if names and names[0].endswith("[rad/s]") else "[as sent]",
           0.1)
    _legend(ax, 5)


def _draw_latency(ax: Axes, f: FlightLog) -> None:
    """Loop latency [ms] from the ATTITUDE's arrival to the setpoint sent."""
    ax.plot(f.t, f["latency_ms"], color="C0", lw=0.8, label="ATTITUDE arrival → setpoint sent")
    _panel(ax, "loop latency", "[ms]", 1.0)
    _legend(ax, 1)


def _draw_external(ax: Axes, f: FlightLog, cols: tuple[str, str, str], label: str, unit: str, span: float) -> None:
    """An external wrench part (f_e [N] world or τ_e [N m] body) per axis, contact shaded."""
    t = f.t
    for i, c in enumerate(cols):
        ax.plot(t, f[c], color=f"C{i}", lw=1.0, label=f"{label.split()[0]}_{'xyz'[i]}")
    _shade(ax, t, f["in_contact"] > 0, "C2", "in contact")
    _panel(ax, f"contact: {label}", unit, span)
    _legend(ax, 4)


def _draw_observed(ax: Axes, f: FlightLog, obs: tuple[str, str, str], ft: tuple[str, str, str], label: str,
                   unit: str, span: float) -> None:
    """The observer's estimate per axis (f̂_e [N] world or τ̂_e [N m] body), the FT sensor's dashed beside it when
    logged, the steps where the estimate was not valid shaded."""
    t = f.t
    invalid = ~(f["obs_valid"] > 0)
    sensor = f.has_sensor
    sym = label.split()[0]
    for i in range(3):
        ax.plot(t, f[obs[i]], color=f"C{i}", lw=1.0, label=f"{sym}_{'xyz'[i]}")
        if sensor:
            ax.plot(t, f[ft[i]], color=f"C{i}", lw=1.0, ls="--", label=f"FT {'xyz'[i]}")
    _shade(ax, t, invalid, "C7", "estimate not valid")
    vs = " vs FT sensor at the CoG (dashed)" if sensor else ""
    _panel(ax, f"observer: {label}{vs}", unit, span)
    _legend(ax, 4)


def _draw_port_energy(ax: Axes, windows: Any) -> None:
    """∫P_ext and ∫P_z [J] over each 2 s window in contact, at the window's end [s]; the largest ∫P_ext marked."""
    ends = windows.t_start + 2.0
    ax.plot(ends, windows.ext, ".", ms=2.0, color="C4", label="∫P_ext (interaction port)")
    ax.plot(ends, windows.z, ".", ms=2.0, color="C2", label="∫P_z (input port)")
    k = int(np.argmax(windows.ext))
    ax.plot([ends[k]], [windows.ext[k]], "v", color="C3", ms=7.0,
            label=f"max ∫P_ext = {windows.ext[k]:.4f} J")
    ax.axhline(0.0, color="0.3", lw=0.7)
    _panel(ax, "port energy over the 2 s in contact ending at t", "[J]", 0.05)
    _legend(ax, 3)


def _draw_motors(ax: Axes, tl: TlogData) -> None:
    """The motor outputs the autopilot reported ([µs] for SERVO_OUTPUT_RAW, else as reported)."""
    for i, name in enumerate(tl.motor_labels):
        ax.plot(tl.motor_t, tl.motor[:, i], color=f"C{i % 10}", lw=1.6 - 0.3 * (i % 4),
                ls=("-", "--", "-.", ":")[i % 4], drawstyle="steps-post", label=name)
    unit = "[µs]" if tl.motor_source == "SERVO_OUTPUT_RAW" else "[as reported]"
    _panel(ax, f"motor outputs reported by the autopilot ({tl.motor_source})", unit,
           20.0 if tl.motor_source == "SERVO_OUTPUT_RAW" else 0.02)
    _legend(ax, 8)


_XYZ = ("x", "y", "z")
# Panels drawn from the CSV alone, by name.
_FLIGHT_PANELS = {"position": _draw_position, "attitude": _draw_attitude, "thrust": _draw_thrust,
                  "torque": _draw_torque, "energy": _draw_energy, "power": _draw_power, "latency": _draw_latency}
# (columns, label, unit, least y span) of the external wrench panels.
_EXTERNAL = {
    "force": (("f_ex", "f_ey", "f_ez"), "f_e external force (world NED)", "[N]", 1.0),
    "ext_torque": (("t_ex", "t_ey", "t_ez"), "τ_e external torque (body FRD)", "[N m]", 0.1),
}
# (estimate columns, FT sensor columns, label, unit, least y span) of the observer panels.
_OBSERVED = {
    "obs_force": (("obs_fx", "obs_fy", "obs_fz"), ("ft_fx", "ft_fy", "ft_fz"), "f̂_e estimate (world NED)", "[N]", 1.0),
    "obs_torque": (("obs_tx", "obs_ty", "obs_tz"), ("ft_tx", "ft_ty", "ft_tz"), "τ̂_e estimate (body FRD)", "[N m]",
                   0.1),
}


PHASE_LINE = "task phase change (CSV)"
MODE_LINE = "autopilot mode / arming change (.tlog)"
"""The legend labels of the event lines: task phase changes dotted grey, mode / arming changes dashed red."""


def _mark_changes(top: Axes, axes: dict[str, Axes], bottom: set[str], f: FlightLog, tl: TlogData | None) -> None:
    """Task phase changes (dotted) and autopilot mode / arming changes (dashed) on every panel, named in the
    timeline's legend; the time axis labelled under the timeline and under the bottom panels."""
    phases = [t0 for t0, _ in f.phase_changes()[1:]]
    modes = [m.t for m in tl.modes[1:]] if tl is not None else []
    for name, ax in axes.items():
        for t0 in phases:
            ax.axvline(t0, color="0.5", lw=0.7, ls=":")
        for t0 in modes:
            ax.axvline(t0, color="C3", lw=0.9, ls="--")
        ax.tick_params(labelbottom=True)
        if name in bottom:
            ax.set_xlabel("vehicle time [s]")
    for k, t0 in enumerate(phases):
        top.axvline(t0, color="0.5", lw=0.7, ls=":", label=PHASE_LINE if k == 0 else None)
    for k, t0 in enumerate(modes):
        top.axvline(t0, color="C3", lw=0.9, ls="--", label=MODE_LINE if k == 0 else None)
    if phases or modes:
        top.legend(loc="upper right", fontsize=7, ncol=2, framealpha=0.7)
    top.tick_params(labelbottom=True)
    top.set_xlabel("vehicle time [s]", fontsize=8)


def _default_title(f: FlightLog, tl: TlogData | None) -> str:
    """The CSV's name, duration [s], control steps (its rows: the summary's ``control_steps``) and contact time
    [s], and the .tlog's name."""
    t = f.t
    contact_s = float(np.sum(np.diff(t)[f["in_contact"][:-1] > 0])) if len(t) > 1 else 0.0
    return (f"{f.path.name}: {t[-1] - t[0]:.1f} s, {len(f)} control steps"
            + (f", contact {contact_s:.1f} s" if f.had_contact else "")
            + (f"; {tl.path.name}" if tl is not None else ""))


def panel_titles(fig: Figure) -> list[str]:
    """The titles of a figure's axes, top to bottom, left to right (the panels :func:`build_figure` drew)."""
    return [ax.get_title(loc="left") for ax in fig.axes if ax.get_title(loc="left")]


def plot_flight(csv_path: str | Path, tlog_path: str | Path | None = None, out: str | Path | None = None,
                title: str | None = None, *, find_tlog: bool = True) -> tuple[Path, Figure]:
    """Read a flight's logs and write the PNG.

    Parameters
    ----------
    csv_path : str or Path
        The per-step CSV.
    tlog_path : str or Path, optional
        The .tlog; by default the file beside the CSV with the same stem, when it exists (``find_tlog``).
    out : str or Path, optional
        The PNG to write (default: the CSV's path with ``.png``); parent folders are created.
    title : str, optional
        The figure's title.
    find_tlog : bool
        Look for the .tlog beside the CSV when ``tlog_path`` is None.

    Returns
    -------
    (Path, Figure)
        The PNG written and the figure drawn.

    Raises
    ------
    PlotError
        Any file that cannot be read or written, a CSV that cannot be plotted, matplotlib missing.
    """
    flight = read_flight_csv(csv_path)
    _import_matplotlib()  # before reading the .tlog: say what to install first
    if tlog_path is None and find_tlog:
        beside = flight.path.with_suffix(".tlog")
        tlog_path = beside if beside.is_file() else None
    tlog = read_tlog(tlog_path) if tlog_path is not None else None
    if flight.skipped:
        print(f"offboard plot: {flight.path}: skipped {flight.skipped} incomplete row(s)", file=sys.stderr)
    if tlog is not None:
        for note in tlog.notes:
            print(f"offboard plot: {tlog.path}: {note}", file=sys.stderr)
        if tlog.span is not None and (tlog.span[1] < flight.t[0] or tlog.span[0] > flight.t[-1]):
            print(f"offboard plot: {tlog.path} does not overlap the CSV in time: is it the same flight?",
                  file=sys.stderr)
    fig = build_figure(flight, tlog, title)
    png = Path(out) if out is not None else flight.path.with_suffix(".png")
    try:
        png.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(png, format="png")
    except OSError as exc:
        raise PlotError(f"{png}: cannot write the PNG ({exc.strerror or exc})") from None
    return png, fig


# ----------------------------------------------------------------------------------------------------- the CLI
def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(allow_abbrev=False,
        prog="offboard plot",
        description="Turn a flight's CSV (offboard fly --log-dir) and its .tlog into one PNG: position, attitude "
                    "vs η*, thrust, torques, energy H_d and port power, contact, autopilot modes and motor outputs.",
        epilog=f"Needs matplotlib: {INSTALL_HINT}. Exit codes: 0 written, 2 refused.",
    )
    p.add_argument("log", metavar="LOG.csv", help="the flight's per-step CSV (flight-STAMP.csv in --log-dir)")
    p.add_argument("--tlog", metavar="FILE", default=None,
                   help="the flight's .tlog (default: LOG.tlog beside the CSV, when it exists)")
    p.add_argument("--out", metavar="FILE.png", default=None, help="the PNG to write (default: LOG.png beside it)")
    p.add_argument("--title", metavar="TEXT", default=None, help="the figure's title (default: the CSV's name)")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``offboard plot``; returns the exit code (0 written, 2 refused)."""
    ns = parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    try:
        png, _ = plot_flight(ns.log, ns.tlog, ns.out, ns.title)
    except PlotError as exc:
        print(f"offboard plot: {exc}", file=sys.stderr)
        return 2
    print(png)
    return 0


if __name__ == "__main__":
    sys.exit(main())
