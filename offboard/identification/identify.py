"""``offboard identify``: the autopilot's rate loop and hover thrust, flown or from a flight's record.

Reads the rate setpoints and responses of a .tlog (and the step windows of its CSV), fits them
(:mod:`offboard.identification.fit`) and can write the rise times into the vehicle file; ``offboard identify
--help`` (:data:`_DESCRIPTION`) says how it is run and what it reports.
"""

from __future__ import annotations

import argparse
import bisect
import csv
import gzip
import json
import math
import os
import re
import shutil
import sys
import tempfile
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from offboard.cli.args import ExitError
from offboard.identification.fit import (
    FirstOrderFit,
    HoverThrustFit,
    fit_first_order_delay,
    fit_first_order_delay_segments,
    fit_hover_thrust,
    rise_time_63,
)

__all__ = ["RateRecord", "identify", "load_rate_record", "load_step_windows", "main", "write_vehicle_rate_loop"]

THROTTLE_IGNORE = 64  # SET_ATTITUDE_TARGET type_mask bit: thrust ignored
ATTITUDE_IGNORE = 128
AXES = ("roll", "pitch", "yaw")
MAV_AUTOPILOT_PX4 = 12
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
WHOLE_RECORD_MAX_DELAY = 0.05  # s: dead-time search of the whole-record fit (smooth IDA-PBC setpoints)
WINDOW_MAX_DELAY = 0.25  # s: dead-time search within step windows (ArduPilot SITL yaw: 0.10 s end to end)
_STEP_PHASE = re.compile(r"^step_(roll|pitch|yaw)_\d+$")

_DESCRIPTION = """``offboard identify``: the autopilot's rate loop and hover thrust, flown or from a flight's record.

Two modes::

    offboard identify --connect URL --arm [--vehicle FILE] [--write] [fly options] [--min-r2 R] [--json]
    offboard identify --from-tlog FLIGHT.tlog [--csv FLIGHT.csv] [--vehicle FILE --write] [--min-r2 R] [--json]

The torque path instead (``--output torque`` or ``motors``, PX4 over Zenoh; :mod:`offboard.identification.torque`)::

    offboard identify --connect URL --arm --output torque [--vehicle FILE] [--write] [fly options]
    offboard identify --output torque --csv FLIGHT.csv --vehicle FILE [--write]

flies ``config/tasks/identify_torque.toml`` (η* steps on every axis) and fits, per axis, the torque delivered per
torque asked, the body's angular damping and the rotors' lag; ``--write`` puts them into the vehicle file
(``[torque_path] gain``, ``[body] angular_damping``, ``[rotors] time_constant``), which the torque path then uses.

The first flies the identification task (:mod:`offboard.tasks.identify`, ``config/tasks/identify.toml``: take off,
wait for a steady hover, small body-rate steps per axis with the other axes at zero rate, back to the hover
attitude between them, abort to hold beyond the limits) with the same app and configuration path as
``offboard fly --task identify --output rates``, then fits the record it wrote. The second fits a record flown
before.

The record is the .tlog every ``offboard fly`` writes (all MAVLink traffic, both directions): the body-rate
setpoints the app sent (SET_ATTITUDE_TARGET with ATTITUDE_IGNORE, stamped with the vehicle's time_boot_ms) and
the body rates and attitude the autopilot reported (ATTITUDE), plus LOCAL_POSITION_NED for the vertical velocity.
When the flight's CSV (same name, ``.csv``) has identification phases (``step_<axis>_<k>``), each axis is fitted
only within its own step windows, where the setpoint is the clean step and the other axes are held at zero rate;
otherwise (e.g. a ``--task step`` flight) over the whole record. Per axis a first-order-plus-dead-time model
(:func:`offboard.identification.fit.fit_first_order_delay_segments`) gives the 63 % rise time (dead time + time
constant: the T_r the rate conversion uses) and its quality R²; the model-free 63 % rise time of each window's
first edge is reported beside it (it includes the link's delay and the 4 ms sampling). The hover thrust is
fitted from ``v̇_z = g − c · thrust · cos φ cos θ``.

With ``--write`` the rise times are written into the vehicle file's ``[rate_loop]`` table for the autopilot that
flew (``time_constants_px4`` or ``time_constants_ardupilot``), changing only that line (comments and layout
kept; axes without a fit keep their value). A fit whose R² is below ``--min-r2`` (default 0.8), a flight that did
not complete or an unknown autopilot is reported and not written. In flight mode the vehicle file is the one
the app flew with (``--vehicle``, default ``config/vehicles/quad_x.toml``); ``--from-tlog --write`` needs an
explicit ``--vehicle``.

Exit codes: 0 fitted (and written with ``--write``); 1 not written (poor fit, unknown autopilot); 2 bad input or
refused (configuration, "abort: refused: not in a steady hover"); 3 the flight aborted or failed safe; 4 the
flight yielded to a mode change.
"""


@dataclass(frozen=True)
class RateRecord:
    """Time series from one flight, on the vehicle's clock [s].

    Attributes
    ----------
    t : array
        ATTITUDE sample times [s] while rate setpoints were being sent.
    rates : array (n, 3)
        Measured body rates [rad/s], body FRD.
    setpoints : array (n, 3)
        Body-rate setpoint [rad/s] in force at each sample (the last one sent before it).
    thrust : array (n,)
        Normalised thrust [0..1] in force at each sample.
    tilt_cos : array (n,)
        cos φ cos θ at each sample.
    t_vz, vz : arrays
        LOCAL_POSITION_NED times [s] and vertical velocity [m/s] (NED, down positive).
    autopilot : str
        ``"px4"``, ``"ardupilot"`` or ``"unknown"``, from the autopilot's HEARTBEAT.
    """

    t: np.ndarray
    rates: np.ndarray
    setpoints: np.ndarray
    thrust: np.ndarray
    tilt_cos: np.ndarray
    t_vz: np.ndarray
    vz: np.ndarray
    autopilot: str


@dataclass(frozen=True)
class AxisResult:
    """One axis's identification.

    Attributes
    ----------
    fit : FirstOrderFit
        The first order plus dead time fitted to the axis (``--write`` writes its lag ``time_constant`` and its
        dead time ``delay`` [s]).
    windows : int
        Number of step windows used (0: the whole record).
    edge_rise_63 : float or None
        Median model-free 63 % rise time [s] of the windows' first edges (None without windows or when no edge
        reached 63 %).
    """

    fit: FirstOrderFit
    windows: int
    edge_rise_63: float | None


def load_rate_record(path: str | Path) -> RateRecord:
    """Read a .tlog into a :class:`RateRecord`.

    Raises
    ------
    ValueError
        If the file has no body-rate setpoints or no ATTITUDE while they were sent.
    FileNotFoundError
        If the file does not exist.
    """
    from pymavlink import mavutil

    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no such .tlog: {p}")
    if p.suffix == ".gz":  # a compressed record (as the recorded SITL flights are kept): read it from a copy
        with tempfile.TemporaryDirectory() as tmp:
            plain = Path(tmp) / p.stem
            with gzip.open(p, "rb") as src, plain.open("wb") as dst:
                shutil.copyfileobj(src, dst)
            return load_rate_record(plain)
    mlog = mavutil.mavlink_connection(str(p), dialect="common")
    sp_t: list[float] = []
    sp_v: list[tuple[float, float, float, float]] = []
    att: list[tuple[float, float, float, float, float, float]] = []
    pos: list[tuple[float, float]] = []
    autopilot = "unknown"
    while True:
        m = mlog.recv_match(blocking=False)
        if m is None:
            break
        kind = m.get_type()
        # body rates and thrust (type_mask 128); not the --lockstep no-op (throttle ignored too: no setpoint)
        if kind == "SET_ATTITUDE_TARGET" and m.type_mask & ATTITUDE_IGNORE and not m.type_mask & THROTTLE_IGNORE:
            v = (m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate, m.thrust)
            if all(math.isfinite(x) for x in v):
                sp_t.append(m.time_boot_ms * 1e-3)
                sp_v.append(v)
        elif kind == "ATTITUDE" and m.get_srcComponent() == 1:
            att.append((m.time_boot_ms * 1e-3, m.roll, m.pitch, m.rollspeed, m.pitchspeed, m.yawspeed))
        elif kind == "LOCAL_POSITION_NED" and m.get_srcComponent() == 1:
            pos.append((m.time_boot_ms * 1e-3, m.vz))
        elif kind == "HEARTBEAT" and m.get_srcComponent() == 1 and autopilot == "unknown":
            autopilot = {MAV_AUTOPILOT_PX4: "px4", MAV_AUTOPILOT_ARDUPILOTMEGA: "ardupilot"}.get(m.autopilot, autopilot)
    if len(sp_t) < 5:
        raise ValueError(f"{p}: no body-rate setpoints (SET_ATTITUDE_TARGET, type_mask 128) in this record: "
                         "identify from a flight flown with --output rates")
    order = np.argsort(sp_t, kind="stable")
    sp_t_sorted = [sp_t[i] for i in order]
    sp_sorted = [sp_v[i] for i in order]
    att.sort()
    rows = []
    for t, roll, pitch, p_, q_, r_ in att:
        # The setpoint the autopilot held over the interval after this sample: the app answers each ATTITUDE with
        # a setpoint stamped with that sample's time, so take the last one stamped at or before it.
        i = bisect.bisect_right(sp_t_sorted, t) - 1
        if i < 0 or t - sp_t_sorted[i] > 0.05:
            continue  # before streaming started, or a gap: not part of the record
        rows.append((t, p_, q_, r_, *sp_sorted[i], math.cos(roll) * math.cos(pitch)))
    if len(rows) < 20:
        raise ValueError(f"{p}: fewer than 20 ATTITUDE samples while rate setpoints were streaming")
    a = np.array(rows)
    keep = np.concatenate([[True], np.diff(a[:, 0]) > 0])  # drop duplicated stamps
    a = a[keep]
    posa = np.array(sorted(pos)) if pos else np.zeros((0, 2))
    return RateRecord(a[:, 0], a[:, 1:4], a[:, 4:7], a[:, 7], a[:, 8], posa[:, 0], posa[:, 1], autopilot)


def load_step_windows(path: str | Path) -> list[tuple[str, float, float]]:
    """The identification task's step windows ``(phase, start [s], end [s])`` from a flight's CSV.

    A window runs from the first row of a ``step_<axis>_<k>`` phase to the first row of the next phase (vehicle
    time). A CSV without such phases gives ``[]``.

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ValueError
        If it has no ``t`` and ``phase`` columns.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no such CSV: {p}")
    windows: list[tuple[str, float, float]] = []
    opener = gzip.open if p.suffix == ".gz" else open
    with opener(p, "rt", newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        if reader.fieldnames is None or "t" not in reader.fieldnames or "phase" not in reader.fieldnames:
            raise ValueError(f"{p}: not a flight CSV (no t and phase columns)")
        current: tuple[str, float] | None = None
        last_t = math.nan
        for row in reader:
            try:
                t = float(row["t"])
            except (TypeError, ValueError):
                continue
            ph = row["phase"] or ""
            if current is not None and ph != current[0]:
                windows.append((current[0], current[1], t))
                current = None
            if current is None and _STEP_PHASE.match(ph):
                current = (ph, t)
            last_t = t
        if current is not None and math.isfinite(last_t):
            windows.append((current[0], current[1], last_t))
    return windows


def _axis_segments(record: RateRecord, windows: Sequence[tuple[str, float, float]], axis: int,
                   ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The record within each step window of ``axis``, from the last sample before the step (the hover's rate)."""
    segs = []
    for name, a, b in windows:
        if name.split("_")[1] != AXES[axis]:
            continue
        i0 = max(int(np.searchsorted(record.t, a, side="left")) - 1, 0)
        i1 = int(np.searchsorted(record.t, b, side="left"))
        if i1 - i0 >= 5:
            segs.append((record.t[i0:i1], record.setpoints[i0:i1, axis], record.rates[i0:i1, axis]))
    return segs


def _first_edge_rise(t: np.ndarray, u: np.ndarray, y: np.ndarray) -> float | None:
    """Model-free 63 % rise time [s] of the first step of a window (until the setpoint next changes)."""
    jumps = np.flatnonzero(np.abs(np.diff(u)) > 0.5 * float(np.max(np.abs(u))))
    if jumps.size == 0:
        return None
    k = int(jumps[0]) + 1  # first sample of the step
    change = np.flatnonzero(np.abs(u[k:] - u[k]) > 1e-9)
    end = k + int(change[0]) if change.size else u.size
    if end - (k - 1) < 5:
        return None
    try:
        return rise_time_63(t[k - 1:end], u[k - 1:end], y[k - 1:end])
    except ValueError:
        return None


def identify(record: RateRecord, gravity: float = 9.81,
             windows: Sequence[tuple[str, float, float]] | None = None, drag_per_mass: float = 0.0,
             ) -> tuple[dict[str, AxisResult], HoverThrustFit | None]:
    """Fit each axis's rate loop and, when the record allows, the hover thrust.

    Parameters
    ----------
    record : RateRecord
    gravity : float
        g [m/s²].
    windows : sequence of (phase, start [s], end [s]) or None
        The identification task's step windows (:func:`load_step_windows`); each axis is then fitted within
        its own windows only, and an axis without a window is left out. None or empty: every axis over the
        whole record.
    drag_per_mass : float
        The vehicle's known vertical drag over its mass D/m [1/s] (vehicle file ``body.drag`` z / mass), used by
        the hover-thrust fit.

    The hover thrust is fitted from the first climb on (vertical speed above 0.1 m/s up): on the ground the
    thrust does not lift the vehicle, and those samples would only say so.

    Raises
    ------
    ValueError
        When an axis cannot be fitted at all (e.g. a flat setpoint over the whole record).
    """
    fits: dict[str, AxisResult] = {}
    for i, axis in enumerate(AXES):
        if windows:
            segs = _axis_segments(record, windows, i)
            if not segs:
                continue
            fit = fit_first_order_delay_segments(segs, max_delay=WINDOW_MAX_DELAY)
            edges = [r for r in (_first_edge_rise(t, u, y) for t, u, y in segs) if r is not None]
            fits[axis] = AxisResult(fit, len(segs), float(np.median(edges)) if edges else None)
        else:
            fit = fit_first_order_delay(record.t, record.setpoints[:, i], record.rates[:, i],
                                        max_delay=WHOLE_RECORD_MAX_DELAY)
            fits[axis] = AxisResult(fit, 0, None)
    hover = None
    if record.t_vz.size >= 20:
        climb = np.flatnonzero(record.vz < -0.1)
        t_air = record.t_vz[climb[0]] if climb.size else record.t_vz[0]
        # Vertical velocity at the ATTITUDE sample times, where the thrust and tilt are known.
        inside = (record.t >= max(record.t_vz[0], t_air)) & (record.t <= record.t_vz[-1])
        if np.count_nonzero(inside) >= 20:
            t = record.t[inside]
            vz = np.interp(t, record.t_vz, record.vz)
            try:
                hover = fit_hover_thrust(t, record.thrust[inside], record.tilt_cos[inside], vz, gravity,
                                         drag_per_mass)
            except ValueError:
                hover = None
    return fits, hover


# ---------------------------------------------------------------------------------------------------- vehicle file
def write_vehicle_rate_loop(path: str | Path, autopilot: str, lags: dict[str, float],
                            dead_times: dict[str, float] | None = None) -> tuple[float, ...]:
    """Put the fitted lags [s] into ``[rate_loop] time_constants_<autopilot>`` of a vehicle file and, when given,
    the fitted dead times [s] into ``dead_times_<autopilot>``.

    Only those entries change (each line is rewritten in place, its trailing comment kept; a missing one is added
    at the top of ``[rate_loop]``); axes missing from a dict keep their value (a missing dead time is 0). The
    result is validated as a vehicle file before it replaces the old one. Returns the three lags written.

    Raises
    ------
    OSError, tomllib.TOMLDecodeError
        When the file cannot be read, parsed or written.
    ValueError
        When the autopilot is not px4/ardupilot, or the file is not a valid vehicle file afterwards.
    """
    if autopilot not in ("px4", "ardupilot"):
        raise ValueError(f"autopilot must be px4 or ardupilot, got {autopilot!r}")
    p = Path(path)
    text = p.read_text(encoding="utf-8")
    key = f"time_constants_{autopilot}"
    data = tomllib.loads(text)
    vals = _rate_loop_values(p, data, key, lags)
    new_text = _with_rate_loop_entry(text, key, "[" + ", ".join(f"{v:g}" for v in vals) + "]")
    if dead_times is not None:
        dkey = f"dead_times_{autopilot}"
        old = list(data.get("rate_loop", {}).get(dkey, [0.0, 0.0, 0.0]))
        if len(old) != 3:
            raise ValueError(f"{p}: rate_loop.{dkey} must have 3 entries, has {len(old)}")
        dvals = [round(float(dead_times[a]), 5) if a in dead_times else float(old[i]) for i, a in enumerate(AXES)]
        new_text = _with_rate_loop_entry(new_text, dkey, "[" + ", ".join(f"{v:g}" for v in dvals) + "]")
        _check_vehicle_text(p, new_text, dkey)
    _check_vehicle_text(p, new_text, key)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(new_text, encoding="utf-8")
    os.replace(tmp, p)
    return vals


def _rate_loop_values(p: Path, data: dict[str, Any], key: str, rise_times: dict[str, float]) -> tuple[float, ...]:
    """The three time constants [s] to write: the fitted rise times (rounded to 10 µs), else the file's values.

    Raises
    ------
    ValueError
        When the entry has not 3 values, or an axis would have neither a fit nor a finite positive value.
    """
    old = list(data.get("rate_loop", {}).get(key, [math.nan] * 3))
    if len(old) != 3:
        raise ValueError(f"{p}: rate_loop.{key} must have 3 entries, has {len(old)}")
    vals = tuple(round(float(rise_times[a]), 5) if a in rise_times else float(old[i]) for i, a in enumerate(AXES))
    if not all(math.isfinite(v) and v > 0.0 for v in vals):
        raise ValueError(f"{p}: rate_loop.{key} would be {vals}: every axis needs a fit or an existing value")
    return vals


def _with_rate_loop_entry(text: str, key: str, new_value: str) -> str:
    """``text`` with ``key = new_value`` in its ``[rate_loop]`` table (:func:`with_entry`)."""
    return with_entry(text, "rate_loop", key, new_value)


def with_entry(text: str, table: str, key: str, new_value: str, writer: str = "offboard identify") -> str:
    """``text`` with ``key = new_value`` in its ``[table]`` table.

    The one-line entry (a number or a one-line array) is rewritten in place (its trailing comment kept); a missing
    one is added at the top of the table, or in a new table at the end, with the comment "written by ``writer``".
    """
    lines = text.splitlines(keepends=True)
    section = None
    header_at = None
    for i, line in enumerate(lines):
        head = re.match(r"^\s*\[\s*([A-Za-z0-9_.-]+)\s*\]\s*(#.*)?$", line)  # a table header, not an array row
        if head:
            section = head.group(1)
            if section == table:
                header_at = i
            continue
        m = re.match(rf"^(\s*{key}\s*=\s*)(\[[^\]\n]*\]|[-+0-9.eE]+)(.*)$", line.rstrip("\r\n"))
        if section == table and m:
            end = line[len(line.rstrip("\r\n")):]
            lines[i] = f"{m.group(1)}{new_value}{m.group(3)}{end}"
            return "".join(lines)
    if header_at is None:
        lines.append(f"\n[{table}]\n{key} = {new_value}  # written by {writer}\n")
    else:
        lines.insert(header_at + 1, f"{key} = {new_value}  # written by {writer}\n")
    return "".join(lines)


def _check_vehicle_text(p: Path, text: str, key: str) -> None:
    """Raise ValueError unless ``text`` is a valid vehicle file (``p`` names it in the message)."""
    from offboard.config.airframe import Airframe
    from offboard.physics.params import ParameterError

    try:
        Airframe.from_dict(tomllib.loads(text), str(p))
    except (ParameterError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{p}: not a valid vehicle file after the change ({exc}); the multi-line entry "
                         f"rate_loop.{key} must be on one line") from None


# ---------------------------------------------------------------------------------------------------- flight
def _run_flight(ns: argparse.Namespace) -> tuple[int, dict[str, Any]]:
    """Fly the identification task with the app (the same configuration path as ``offboard fly``)."""
    from offboard.cli.fly import fly, make_app
    from offboard.config.fly import build_config

    cfg = build_config(ns)
    app = make_app(cfg, out=sys.stderr)

    code = fly(app)
    info = {"exit_code": code, "exit_reason": app.stats.exit_reason, "tlog": app.stats.extra.get("tlog"),
            "csv": app.stats.extra.get("csv"), "autopilot": app.stats.extra.get("autopilot"),
            "vehicle": cfg.vehicle_file}
    return code, info


def _parser() -> argparse.ArgumentParser:
    from offboard.cli.args import RawHelpFormatter, plain
    from offboard.config.fly import add_config_arguments

    p = argparse.ArgumentParser(allow_abbrev=False, prog="offboard identify", description=plain(_DESCRIPTION),
                                formatter_class=RawHelpFormatter)
    i = p.add_argument_group("identification")
    i.add_argument("--from-tlog", default=None, help="fit the .tlog of a flight flown before (default: none, fly)")
    i.add_argument("--csv", default=None, help="with --from-tlog: the flight's CSV (default: the .tlog's name, .csv); "
                   "with --output torque: the torque identification's CSV to fit (no flight)")
    i.add_argument("--write", action="store_true", help="write the fitted rise times into --vehicle")
    i.add_argument("--min-r2", type=float, default=0.8,
                   help="smallest fit quality R^2 accepted for --write (default 0.8)")
    i.add_argument("--json", action="store_true", help="print the result as JSON (the flight's messages on stderr)")
    add_config_arguments(p)
    p.set_defaults(vehicle=None)  # to tell an explicit --vehicle from the default (--from-tlog --write needs one)
    return p


def _result(record: RateRecord, fits: dict[str, AxisResult], hover: HoverThrustFit | None) -> dict[str, Any]:
    return {
        "autopilot": record.autopilot,
        "samples": int(record.t.size),
        "duration_s": float(record.t[-1] - record.t[0]),
        "method": "step windows" if any(r.windows for r in fits.values()) else "whole record",
        "rate_loop": {a: {"rise_time_63_s": r.fit.rise_time_63, "time_constant_s": r.fit.time_constant,
                          "delay_s": r.fit.delay, "r_squared": r.fit.r_squared, "rms_error": r.fit.rms_error,
                          "windows": r.windows, "edge_rise_63_s": r.edge_rise_63} for a, r in fits.items()},
        "hover_thrust": None if hover is None else {"value": hover.hover_thrust, "r_squared": hover.r_squared},
    }


def _print_text(result: dict[str, Any]) -> None:
    print(f"autopilot {result['autopilot']}, {result['samples']} samples over {result['duration_s']:.1f} s, "
          f"fitted over the {result['method']}")
    for a, f in result["rate_loop"].items():
        edge = f["edge_rise_63_s"]
        extra = f"   first edges {edge:.4f} s" if edge is not None else ""
        print(f"  {a:5s}: 63 % rise {f['rise_time_63_s']:.4f} s (T_r {f['time_constant_s']:.4f} s + delay "
              f"{f['delay_s']:.3f} s)   R^2 = {f['r_squared']:.3f}   rms {f['rms_error']:.4f} rad/s"
              f"   windows {f['windows']}{extra}")
    h = result["hover_thrust"]
    if h is not None:
        print(f"  hover thrust {h['value']:.4f}   R^2 = {h['r_squared']:.3f}")


def main(argv: Sequence[str] | None = None) -> int:
    """``offboard identify`` (see ``offboard identify --help``); returns the exit code."""
    p = _parser()
    ns = p.parse_args(list(sys.argv[1:] if argv is None else argv))
    if ns.output in ("torque", "motors"):
        from offboard.identification.torque_cli import main_torque

        return main_torque(p, ns)
    flight: dict[str, Any] | None = None
    flight_code = 0
    try:
        if ns.from_tlog is None:
            flight_code, flight = _fly(p, ns)
            tlog, csv_path, vehicle = _flown_record(flight, flight_code, ns)
        else:
            tlog, csv_path, vehicle = _given_record(p, ns)
        record, fits, hover = _fit(tlog, csv_path, vehicle, ns.csv, flight_code)
    except ExitError as done:
        return done.code
    result = _result(record, fits, hover)
    if flight is not None:
        result["flight"] = flight
    result["written"] = None
    code = _flight_outcome(flight, flight_code)
    if ns.write:
        code = code or _write(result, fits, record.autopilot, vehicle, ns.min_r2)
    _report(result, record.autopilot, ns.json)
    if flight is not None and code:
        print(f"offboard identify: the flight did not complete ({flight['exit_reason']}): nothing written",
              file=sys.stderr)
    return code


def _fly(p: argparse.ArgumentParser, ns: argparse.Namespace) -> tuple[int, dict[str, Any]]:
    """Check the flight flags, then fly the identification task; its exit code and flight info.

    Raises
    ------
    ExitError
        With code 2 when the configuration is invalid (nothing was sent).
    """
    from offboard.config.fly import CONFIG_DIR
    from offboard.physics.params import ParameterError

    if ns.connect is None and ns.link is None:
        p.error("give --connect URL (or --link FILE) to fly the identification, or --from-tlog FILE to fit a "
                "record")
    if ns.task not in (None, "identify"):
        p.error(f"offboard identify flies --task identify, not --task {ns.task}")
    ns.task = "identify"
    if ns.vehicle is None:
        ns.vehicle = str(CONFIG_DIR / "vehicles/quad_x.toml")
    try:
        return _run_flight(ns)
    except ParameterError as exc:
        print(f"offboard identify: invalid configuration, nothing was sent: {exc}", file=sys.stderr)
        raise ExitError(2) from None


def _flown_record(
    flight: dict[str, Any], flight_code: int, ns: argparse.Namespace
) -> tuple[Path, Path | None, Path | None]:
    """The .tlog, CSV and vehicle file of the flight just flown.

    Raises
    ------
    ExitError
        With the flight's code (1 if it had none) when the flight left no .tlog.
    """
    if not flight["tlog"] or not Path(flight["tlog"]).is_file():
        print(f"offboard identify: the flight left no record ({flight['exit_reason']})", file=sys.stderr)
        raise ExitError(flight_code or 1)
    csv_path = Path(flight["csv"]) if flight["csv"] else None
    return Path(flight["tlog"]), csv_path, Path(ns.vehicle)


def _given_record(p: argparse.ArgumentParser, ns: argparse.Namespace) -> tuple[Path, Path | None, Path | None]:
    """The .tlog of ``--from-tlog``, its CSV (``--csv``, else the same name) and the ``--vehicle`` file, if any."""
    if ns.write and ns.vehicle is None:
        p.error("--write needs --vehicle FILE")
    tlog = Path(ns.from_tlog)
    if ns.csv:
        csv_path = Path(ns.csv)
    elif tlog.name.endswith(".tlog.gz"):  # FLIGHT.tlog.gz: its CSV is FLIGHT.csv.gz (or FLIGHT.csv)
        base = tlog.with_name(tlog.name[: -len(".tlog.gz")])
        csv_path = base.with_suffix(".csv.gz") if base.with_suffix(".csv.gz").is_file() else base.with_suffix(".csv")
    else:
        csv_path = tlog.with_suffix(".csv")
    return tlog, csv_path, Path(ns.vehicle) if ns.vehicle else None


def _fit(
    tlog: Path, csv_path: Path | None, vehicle: Path | None, csv_given: str | None, flight_code: int
) -> tuple[RateRecord, dict[str, AxisResult], HoverThrustFit | None]:
    """Load the record and its step windows and fit them, with g [m/s²] and vertical drag from the vehicle file.

    Raises
    ------
    ExitError
        With the flight's code (2 if none) when a file cannot be read or the fit fails.
    """
    from offboard.physics.params import ParameterError

    try:
        gravity, drag = 9.81, 0.0
        if vehicle is not None:
            from offboard.config.airframe import load_airframe

            af = load_airframe(vehicle)
            gravity, drag = af.gravity, af.drag[2] / af.mass
        record = load_rate_record(tlog)
        windows = load_step_windows(csv_path) if csv_path is not None and (csv_path.is_file() or csv_given) else []
        fits, hover = identify(record, gravity, windows, drag)
    except (OSError, ValueError, ParameterError) as exc:
        print(f"offboard identify: {exc}", file=sys.stderr)
        raise ExitError(flight_code or 2) from None
    return record, fits, hover


def _flight_outcome(flight: dict[str, Any] | None, flight_code: int) -> int:
    """0 for a record flown before or a complete flight; 2 if the task refused (not in a steady hover); else the
    flight's code (3 for an aborted task), or 3."""
    if flight is None:
        return 0
    reason = flight["exit_reason"]
    if reason.endswith(": complete"):
        return 0
    if "abort: refused" in reason:
        return 2
    return flight_code or 3


def _report(result: dict[str, Any], autopilot: str, as_json: bool) -> None:
    """Print the result, as JSON or as text with what was written."""
    if as_json:
        print(json.dumps(result, indent=2))
        return
    _print_text(result)
    if result["written"]:
        w = result["written"]
        print(f"wrote rate_loop.time_constants_{autopilot} = {w['values']} and dead_times_{autopilot} = "
              f"{w['dead_times']} into {w['file']}")


def _write(result: dict[str, Any], fits: dict[str, AxisResult], autopilot: str, vehicle: Path | None,
           min_r2: float) -> int:
    """Write the rise times when the fits allow it; 0 written, 1 not written, 2 the file could not be updated."""
    assert vehicle is not None
    weak = [a for a, r in fits.items() if not r.fit.r_squared >= min_r2]
    if weak or not fits:
        print(f"offboard identify: not written: fit quality below {min_r2} on {', '.join(weak) or 'every axis'}; "
              "fly a record with steps on those axes", file=sys.stderr)
        return 1
    if autopilot not in ("px4", "ardupilot"):
        print("offboard identify: not written: the autopilot is unknown in this record", file=sys.stderr)
        return 1
    try:
        vals = write_vehicle_rate_loop(vehicle, autopilot, {a: r.fit.time_constant for a, r in fits.items()},
                                       {a: r.fit.delay for a, r in fits.items()})
    except (OSError, ValueError, tomllib.TOMLDecodeError) as exc:
        print(f"offboard identify: cannot update {vehicle}: {exc}", file=sys.stderr)
        return 2
    result["written"] = {"file": str(vehicle), "key": f"rate_loop.time_constants_{autopilot}", "values": list(vals),
                         "dead_times_key": f"rate_loop.dead_times_{autopilot}",
                         "dead_times": [round(fits[a].fit.delay, 5) if a in fits else None for a in AXES]}
    _warn_stale_gains(vehicle, autopilot)
    return 0


def _warn_stale_gains(vehicle: str | Path, autopilot: str) -> None:
    """Say so when the file's ``gains_<autopilot>`` (measured against the time constants just replaced) are not 1."""
    from offboard.config.airframe import load_airframe
    from offboard.physics.params import ParameterError

    try:
        gains = load_airframe(vehicle).rate_gains(autopilot)
    except ParameterError:
        return
    if gains != (1.0, 1.0, 1.0):
        print(f"offboard identify: {vehicle}'s [rate_loop] gains_{autopilot} = {list(gains)} were measured against "
              "the time constants just replaced: measure them again (offboard verify --write-rate-gains)",
              file=sys.stderr)


if __name__ == "__main__":
    sys.exit(main())
