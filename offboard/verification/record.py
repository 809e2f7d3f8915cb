"""A flight's record as ``offboard verify`` reads it: the CSV's columns it needs and the step windows in it.

Columns (offboard/records/record.py): ``t`` [s, vehicle clock], ``phase``, ``roll, pitch, yaw`` η [rad, ZYX],
``vx, vy, vz`` [m/s, world NED], ``att_roll, att_pitch, att_yaw`` η* [rad] in force from that cycle on,
``z_rho`` [N], ``saturated`` (0/1), ``param_set``. A window is a run of rows of one phase ``verify_<axis>_<k>``
(:func:`offboard.tasks.verify.window_phase`), taken from the last row before it (the state the step starts from).
"""

from __future__ import annotations

import csv
import gzip
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from offboard.verification.fit import MIN_SAMPLES, Window

__all__ = ["AXES", "FlightRecord", "StepWindow", "directions", "load_csv", "step_windows", "thrust_axis_speed",
           "truth_latency", "with_truth"]

AXES = ("roll", "pitch", "yaw")
_NEEDED = ("t", "phase", "roll", "pitch", "yaw", "vx", "vy", "vz", "att_roll", "att_pitch", "att_yaw", "z_rho")
_LOOP = ("p", "q", "r", "tau_bar_x", "tau_bar_y", "tau_bar_z")  # the law's input rates and output torque


@dataclass(frozen=True)
class FlightRecord:
    """The columns of one flight that the verification uses (rows in time order).

    Attributes
    ----------
    t : array (n,)
        Vehicle time [s].
    phase : tuple of str
    euler : array (n, 3)
        η = (φ, θ, ψ) [rad], ZYX; ψ unwrapped.
    velocity : array (n, 3)
        [m/s] world NED.
    attitude_sp : array (n, 3)
        η* [rad]; ψ* unwrapped to within π of ψ.
    z_rho : array (n,)
        z_ρ [N].
    saturated : array (n,) of bool
    param_set : tuple of str
        Non-empty where an in-flight PARAM_SET took effect.
    source : str
        Where it came from (file name, or "truth").
    rates : array (n, 3) or None
        ω [rad/s] body FRD as the law read it (the CSV's ``p, q, r``); None when the CSV lacks them.
    torque : array (n, 3) or None
        τ̄ [N m] body FRD, the law's output (``tau_bar_*``); None when the CSV lacks it.
    velocity_new : array (n,) of bool or None
        True where a new velocity sample reached the law (the velocity columns changed): the rows between two
        are the law acting on a held velocity. Kept by :func:`with_truth` (it is the law's, not the body's).
    """

    t: np.ndarray
    phase: tuple[str, ...]
    euler: np.ndarray
    velocity: np.ndarray
    attitude_sp: np.ndarray
    z_rho: np.ndarray
    saturated: np.ndarray
    param_set: tuple[str, ...]
    source: str = ""
    rates: np.ndarray | None = None
    torque: np.ndarray | None = None
    velocity_new: np.ndarray | None = None

    @property
    def phases(self) -> list[str]:
        """The distinct phases in order of first appearance."""
        return list(dict.fromkeys(self.phase))


def _float(v: str) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return math.nan


def load_csv(path: str | Path) -> FlightRecord:
    """Read a flight's CSV (``.csv`` or ``.csv.gz``).

    Raises
    ------
    FileNotFoundError
        If there is no such file.
    ValueError
        If it lacks a column the verification needs, or has no finite row.
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no such CSV: {p}")
    opener = gzip.open if p.suffix == ".gz" else open
    rows: list[list[float]] = []
    loop: list[list[float]] = []
    phases: list[str] = []
    sat: list[bool] = []
    psets: list[str] = []
    with opener(p, "rt", newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)  # by column index, not a dict of every column per row (0.45 -> 0.3 s a flight)
        names = next(reader, [])
        missing = [c for c in _NEEDED if c not in names]
        if missing:
            raise ValueError(f"{p}: not a flight CSV of offboard fly (missing columns {', '.join(missing)})")
        has_loop = all(c in names for c in _LOOP)
        col = {c: i for i, c in enumerate(names)}  # a repeated name: its last column, as a DictReader's
        need = [col[c] for c in _NEEDED if c != "phase"]
        loop_cols = [col[c] for c in _LOOP] if has_loop else []
        i_phase, i_sat, i_pset = col["phase"], col.get("saturated"), col.get("param_set")
        width = len(names)
        for row in reader:
            if not row:
                continue  # DictReader skips empty lines too
            if len(row) < width:  # DictReader's restval: a missing cell reads as None
                row = row + [None] * (width - len(row))  # type: ignore[list-item]
            vals = [_float(row[i]) for i in need]
            if not all(math.isfinite(v) for v in vals):
                continue
            rows.append(vals)
            if has_loop:
                loop.append([_float(row[i]) for i in loop_cols])
            phases.append(row[i_phase] or "")
            sat.append((row[i_sat] if i_sat is not None else "0") not in ("", "0"))
            psets.append((row[i_pset] if i_pset is not None else "") or "")
    if not rows:
        raise ValueError(f"{p}: no row with finite t, attitude, velocity, eta* and z_rho")
    a = np.array(rows)
    order = np.argsort(a[:, 0], kind="stable")
    a = a[order]
    keep = np.concatenate([[True], np.diff(a[:, 0]) > 0.0])  # a repeated stamp: keep the first
    a = a[keep]
    idx = order[keep]
    euler = a[:, 1:4].copy()
    euler[:, 2] = np.unwrap(euler[:, 2])
    att = a[:, 7:10].copy()
    att[:, 2] = euler[:, 2] + (att[:, 2] - euler[:, 2] + math.pi) % (2.0 * math.pi) - math.pi
    lp = np.array(loop)[idx] if has_loop else None
    if lp is not None and not np.all(np.isfinite(lp)):
        lp = None
    vel = a[:, 4:7]
    new = np.concatenate([[True], np.any(np.diff(vel, axis=0) != 0.0, axis=1)])
    return FlightRecord(a[:, 0], tuple(phases[i] for i in idx), euler, vel, att, a[:, 10],
                        np.array([sat[i] for i in idx]), tuple(psets[i] for i in idx), str(p),
                        None if lp is None else lp[:, :3], None if lp is None else lp[:, 3:], new)


def with_truth(record: FlightRecord, t: np.ndarray, euler: np.ndarray, velocity: np.ndarray,
               latency: tuple[float, float] = (0.0, 0.0)) -> FlightRecord:
    """The record with η and the velocity replaced by a truth trajectory (times [s] on the vehicle clock, ZYX
    Euler [rad], NED velocity [m/s]) interpolated at the record's times less ``latency`` (attitude, velocity
    [s]: what a noise-free estimate with the record's own latency would have reported, see
    :func:`truth_latency`); η*, z_ρ and the phases stay the record's (the inputs the law applied). Rows outside
    the truth's time span are dropped. The law's own columns (its rates, torque, which rows had a new velocity)
    stay the record's: the loop's timing is measured from them.

    Raises
    ------
    ValueError
        If the truth does not overlap the record.
    """
    t = np.asarray(t, dtype=float)
    inside = (record.t >= t[0]) & (record.t <= t[-1])
    if np.count_nonzero(inside) < MIN_SAMPLES:
        raise ValueError("the truth trajectory does not cover the record")
    tr = record.t[inside]
    e = np.asarray(euler, dtype=float).copy()
    e[:, 2] = np.unwrap(e[:, 2])
    eu = np.column_stack([np.interp(tr - latency[0], t, e[:, i]) for i in range(3)])
    # the truth's yaw branch next to the record's
    eu[:, 2] += 2.0 * math.pi * np.round((record.euler[inside, 2] - eu[:, 2]) / (2.0 * math.pi))
    vel = np.column_stack([np.interp(tr - latency[1], t, np.asarray(velocity)[:, i]) for i in range(3)])
    ph = tuple(p for p, k in zip(record.phase, inside, strict=True) if k)
    ps = tuple(p for p, k in zip(record.param_set, inside, strict=True) if k)
    def cut(x: np.ndarray | None) -> np.ndarray | None:
        return None if x is None else x[inside]

    return replace(record, t=tr, phase=ph, euler=eu, velocity=vel, attitude_sp=record.attitude_sp[inside],
                   z_rho=record.z_rho[inside], saturated=record.saturated[inside], param_set=ps, source="truth",
                   rates=cut(record.rates), torque=cut(record.torque), velocity_new=cut(record.velocity_new))


def truth_latency(record: FlightRecord, t: np.ndarray, euler: np.ndarray, velocity: np.ndarray,
                  search: tuple[float, float] = (-0.03, 0.06), step: float = 2.5e-4) -> tuple[float, float]:
    """The record's latency against a truth trajectory [s]: (attitude, velocity along thrust), each the shift L
    that makes the truth at t − L closest (rms) to the record at t over its verify windows.

    The attitude's L is taken on roll and pitch, the velocity's on u along thrust (a held 50 Hz velocity lags
    by about half its period more than the 250 Hz attitude).

    Raises
    ------
    ValueError
        If the record has no verify window inside the truth's span.
    """
    t = np.asarray(t, dtype=float)
    rows = np.array([p.startswith("verify_") for p in record.phase]) & (record.t >= t[0] - search[0]) & \
        (record.t <= t[-1] - search[1])
    if np.count_nonzero(rows) < MIN_SAMPLES:
        raise ValueError("no verify window inside the truth's time span")
    tr = record.t[rows]
    e = np.asarray(euler, dtype=float)
    v = np.asarray(velocity, dtype=float)
    u_true = thrust_axis_speed(e, v)
    u_rec = thrust_axis_speed(record.euler[rows], record.velocity[rows])
    shifts = np.arange(search[0], search[1] + 0.5 * step, step)

    def best(cost: Callable[[float], float]) -> float:
        return float(shifts[int(np.argmin([cost(L) for L in shifts]))])

    att = best(lambda L: float(sum(np.mean((np.interp(tr - L, t, e[:, i]) - record.euler[rows, i]) ** 2)
                                   for i in (0, 1))))
    vel = best(lambda L: float(np.mean((np.interp(tr - L, t, u_true) - u_rec) ** 2)))
    return att, vel


def thrust_axis_speed(euler: np.ndarray, velocity: np.ndarray) -> np.ndarray:
    """u = G₁·ẋ [m/s]: the velocity along the thrust axis G₁ = −R(η) e₃ (upwards for a level vehicle)."""
    phi, theta, psi = euler[:, 0], euler[:, 1], euler[:, 2]
    b0 = np.cos(phi) * np.sin(theta) * np.cos(psi) + np.sin(phi) * np.sin(psi)
    b1 = np.cos(phi) * np.sin(theta) * np.sin(psi) - np.sin(phi) * np.cos(psi)
    b2 = np.cos(phi) * np.cos(theta)
    return -(b0 * velocity[:, 0] + b1 * velocity[:, 1] + b2 * velocity[:, 2])


@dataclass(frozen=True)
class StepWindow:
    """One window of the record, ready to fit.

    Attributes
    ----------
    window : Window
    axis : str
        roll, pitch, yaw or thrust.
    step : float
        The input's jump at the window's start: Δη* [rad] or Δz_ρ [N].
    saturated : float
        Fraction of the window's rows whose setpoint saturated.
    tail_error : float
        |mean of output − input| over the window's last 0.5 s for a rotational window [rad] (what a settled
        window keeps small); 0 for a thrust window.
    param_set : bool
        An in-flight parameter change took effect inside the window.
    rows : (int, int)
        The record's rows of the window, [start, stop) (start: the row before the step).
    """

    window: Window
    axis: str
    step: float
    saturated: float
    tail_error: float
    param_set: bool
    rows: tuple[int, int] = (0, 0)


def step_windows(record: FlightRecord, axis: str) -> list[StepWindow]:
    """The windows ``verify_<axis>_<k>`` of the record, in time order (``axis``: roll, pitch, yaw or thrust).

    Windows with fewer than :data:`~offboard.verification.fit.MIN_SAMPLES` rows are left out."""
    prefix = f"verify_{axis}_"
    out: list[StepWindow] = []
    n = record.t.size
    i = 0
    u_thrust = thrust_axis_speed(record.euler, record.velocity) if axis == "thrust" else None
    while i < n:
        ph = record.phase[i]
        if not (ph.startswith(prefix) and ph[len(prefix):].isdigit()):
            i += 1
            continue
        j = i
        while j < n and record.phase[j] == ph:
            j += 1
        s = max(i - 1, 0)
        sl = slice(s, j)
        t = record.t[sl]
        if axis == "thrust":
            assert u_thrust is not None
            y = u_thrust[sl]
            tilt = np.cos(record.euler[sl, 0]) * np.cos(record.euler[sl, 1])
            inputs = np.column_stack([record.z_rho[sl], tilt])
            step = float(record.z_rho[i] - record.z_rho[s])
        else:
            k = AXES.index(axis)
            y = record.euler[sl, k]
            inputs = record.attitude_sp[sl, k].reshape(-1, 1)
            step = float(record.attitude_sp[i, k] - record.attitude_sp[s, k])
        if t.size >= MIN_SAMPLES:
            tail = t >= t[-1] - 0.5
            err = 0.0 if axis == "thrust" else float(abs(np.mean(y[tail] - inputs[tail, 0])))
            out.append(StepWindow(Window(ph, t.copy(), y.copy(), inputs.copy()), axis, step,
                                  float(np.mean(record.saturated[i:j])), err, any(record.param_set[i:j]), (s, j)))
        i = j
    return out


def directions(windows: Sequence[StepWindow], threshold: float) -> tuple[int, int]:
    """(steps up, steps down) among ``windows`` whose |step| exceeds ``threshold``."""
    up = sum(1 for w in windows if w.step > threshold)
    down = sum(1 for w in windows if w.step < -threshold)
    return up, down
