"""Energy at the ports during contact, from a flight's CSV: ∫P dt over every 2 s window fully in contact.

The closed loop of the paper (Sec. IV, Prop. 2) is port-Hamiltonian,

    dH_d/dt = −q̇ᵀ R_d q̇ + P_z + P_ext,

with H_d the desired body's energy, R_d ⪰ 0 its damping (the CSV's ``dissipation`` is q̇ᵀR_d q̇ [W]), P_z = q̇ᵀ G z
the power of the high-level input z (the task's push; ``power_z``) and P_ext the power of the external wrench at
the interaction port (``power_ext``: f_e·ẋ + τ_e·ω for m_d = m, the wrench the controller was given). Passivity
from w_e to q̇ is what lets the body touch any passive environment stably; a *passive* environment (the ceiling:
a spring k_wall and viscous friction μ) can give back to the body at most the elastic energy stored in it, so
over any stretch of contact ∫P_ext dt ≤ ½ k_wall δ², δ the penetration at the start. Energy *generated* at the
interaction port is ∫P_ext dt above that bound: a wrench estimate that leads the true wrench, a sensor sample
held too long, a lagging actuator make the port look active. :func:`port_energy` measures it; the tolerance and
its justification are in ``docs/observer.md``.

Windows: every sample that starts a stretch of ``window`` seconds lying entirely inside one contact run (steps
with ``in_contact`` = 1, no gap in ``t`` longer than ``max_gap``) starts one window; the window's energy is the
trapezoid integral of the power over it (the end point interpolated). The quadrature uncertainty of a window is
the difference to the zero-order-hold (left rectangle) sum, the two ways a 250 Hz record of a 1 kHz-held power can
be integrated.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "COLUMNS", "ESTIMATE_COLUMNS", "EnergyError", "EstimateEnergy", "PortEnergy", "WindowFigure", "WindowSeries",
    "check_tolerance", "estimate_error_energy", "port_energy", "port_energy_csv", "read_columns", "window_series",
]

#: Columns read from the flight CSV (offboard.records.log.CSV_COLUMNS).
COLUMNS: tuple[str, ...] = ("t", "power_ext", "power_z", "dissipation", "hamiltonian", "in_contact")


class EnergyError(ValueError):
    """Input that cannot be analysed (missing column, non-monotonic time, bad window); the message says why."""


@dataclass(frozen=True)
class WindowFigure:
    """The largest integrated power over the windows, for one port.

    Attributes
    ----------
    max_j : float
        max over windows of ∫P dt [J] (NaN when there is no window).
    t_start : float
        Start [s] (the CSV's vehicle time) of the window where it occurs (NaN without a window).
    quadrature_j : float
        Largest |trapezoid − left-rectangle| [J] over the windows: the sampling uncertainty of the figures.
    """

    max_j: float
    t_start: float
    quadrature_j: float


@dataclass(frozen=True)
class PortEnergy:
    """Port energies of one flight over the windows fully in contact.

    Attributes
    ----------
    window : float
        Window length [s].
    windows : int
        Number of windows (one per sample that starts a full window in contact).
    contact_s : float
        Total time [s] in contact runs.
    ext : WindowFigure
        ∫P_ext dt, the interaction port (the one monitored: see the module docstring).
    z : WindowFigure
        ∫P_z dt, the task's input port (information: the task pushes on purpose).
    balance_j : float
        max over windows of |ΔH_d − ∫(P_z + P_ext − dissipation) dt| [J]: energy no port accounts for (the
        ZOH, the actuator's lag, model error); NaN without a window.
    """

    window: float
    windows: int
    contact_s: float
    ext: WindowFigure
    z: WindowFigure
    balance_j: float

    def as_dict(self) -> dict[str, float | int | None]:
        """JSON-ready figures (None for NaN), keys with their units."""
        def f(v: float) -> float | None:
            return None if not math.isfinite(v) else round(float(v), 6)

        return {"window_s": self.window, "windows": self.windows, "contact_s": f(self.contact_s),
                "ext_max_j": f(self.ext.max_j), "ext_max_t_s": f(self.ext.t_start),
                "ext_quadrature_j": f(self.ext.quadrature_j), "z_max_j": f(self.z.max_j),
                "z_max_t_s": f(self.z.t_start), "balance_max_j": f(self.balance_j)}


def _runs(t: np.ndarray, contact: np.ndarray, max_gap: float) -> list[tuple[int, int]]:
    """[start, end) index ranges of the contact runs (no gap in t above max_gap inside a run)."""
    runs: list[tuple[int, int]] = []
    start: int | None = None
    for i in range(len(t)):
        inside = bool(contact[i])
        if inside and start is not None and t[i] - t[i - 1] > max_gap:
            runs.append((start, i))
            start = i
        elif inside and start is None:
            start = i
        elif not inside and start is not None:
            runs.append((start, i))
            start = None
    if start is not None:
        runs.append((start, len(t)))
    return runs


def _window_integrals(t: np.ndarray, p: np.ndarray, window: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For one run: (start times, trapezoid ∫, left-rectangle ∫) of every full window starting at a sample."""
    trap = np.concatenate(([0.0], np.cumsum(0.5 * (p[1:] + p[:-1]) * np.diff(t))))
    rect = np.concatenate(([0.0], np.cumsum(p[:-1] * np.diff(t))))
    starts = np.flatnonzero(t + window <= t[-1] + 1e-9)
    if starts.size == 0:
        return np.zeros(0), np.zeros(0), np.zeros(0)
    ends = t[starts] + window
    # the end point inside its sample interval: trapezoid by interpolation of the cumulative integral (exact for
    # a power linear over the interval), rectangle by holding the power of the interval's first sample
    trap_w = np.interp(ends, t, trap) - trap[starts]
    k = np.clip(np.searchsorted(t, ends, side="right") - 1, 0, len(t) - 1)
    rect_w = rect[k] + p[k] * (ends - t[k]) - rect[starts]
    return t[starts], trap_w, rect_w


def _figure(s: np.ndarray, a: np.ndarray, b: np.ndarray) -> WindowFigure:
    if a.size == 0:
        return WindowFigure(math.nan, math.nan, math.nan)
    i = int(np.argmax(a))
    return WindowFigure(float(a[i]), float(s[i]), float(np.max(np.abs(a - b))))


@dataclass(frozen=True)
class WindowSeries:
    """Every window fully in contact, in time order of its start.

    Attributes
    ----------
    t_start : ndarray
        Window start [s] (the CSV's vehicle time).
    ext, z : ndarray
        ∫P_ext dt and ∫P_z dt [J] over each window (trapezoid).
    ext_rect : ndarray
        ∫P_ext dt [J] by the left rectangle (zero-order hold), for the quadrature uncertainty.
    z_rect : ndarray
        The same for P_z.
    balance : ndarray
        |ΔH_d − ∫(P_z + P_ext − dissipation) dt| [J] over each window.
    contact_s : float
        Total time [s] in contact runs.
    """

    t_start: np.ndarray
    ext: np.ndarray
    z: np.ndarray
    ext_rect: np.ndarray
    z_rect: np.ndarray
    balance: np.ndarray
    contact_s: float


def _validated(columns: Mapping[str, Sequence[float] | np.ndarray], window: float, max_gap: float,
               names: Sequence[str] = COLUMNS, what: str = "the flight CSV's") -> dict[str, np.ndarray]:
    """The columns ``names`` as float arrays, rows with a non-finite value dropped; EnergyError when unusable."""
    if not (math.isfinite(window) and window > 0.0):
        raise EnergyError(f"window must be a finite number of seconds > 0, got {window!r}")
    if not (math.isfinite(max_gap) and max_gap > 0.0):
        raise EnergyError(f"max_gap must be a finite number of seconds > 0, got {max_gap!r}")
    missing = [c for c in names if c not in columns]
    if missing:
        raise EnergyError(f"missing column(s) {', '.join(missing)}: give {what} {', '.join(names)}")
    cols = {c: np.asarray(columns[c], dtype=float) for c in names}
    n = {len(v) for v in cols.values()}
    if len(n) != 1:
        raise EnergyError(f"columns of different lengths {sorted(n)}: give one value per control step in each")
    good = np.all(np.isfinite(np.column_stack(list(cols.values()))), axis=1) if n != {0} else np.zeros(0, bool)
    cols = {c: v[good] for c, v in cols.items()}
    t = cols["t"]
    if t.size > 1 and np.any(np.diff(t) <= 0.0):
        i = int(np.flatnonzero(np.diff(t) <= 0.0)[0])
        raise EnergyError(f"t must be strictly increasing: t[{i + 1}] = {t[i + 1]} after {t[i]} (one flight per CSV)")
    return cols


def window_series(columns: Mapping[str, Sequence[float] | np.ndarray], window: float = 2.0,
                  max_gap: float = 0.1) -> WindowSeries:
    """The integrated port powers of every ``window`` s stretch fully in contact (arguments as :func:`port_energy`).

    Raises
    ------
    EnergyError
        As :func:`port_energy`.
    """
    cols = _validated(columns, window, max_gap)
    t = cols["t"]
    contact = cols["in_contact"] > 0.5
    pe, pz, d, h = cols["power_ext"], cols["power_z"], cols["dissipation"], cols["hamiltonian"]
    parts: list[tuple[np.ndarray, ...]] = []
    contact_s = 0.0
    for a, b in _runs(t, contact, max_gap):
        tr = t[a:b]
        contact_s += float(tr[-1] - tr[0]) if b - a > 1 else 0.0
        s, e, er = _window_integrals(tr, pe[a:b], window)
        _, z, zr = _window_integrals(tr, pz[a:b], window)
        _, net, _ = _window_integrals(tr, pz[a:b] + pe[a:b] - d[a:b], window)
        dh = np.interp(s + window, tr, h[a:b]) - h[a:b][np.searchsorted(tr, s)] if s.size else np.zeros(0)
        parts.append((s, e, z, er, zr, np.abs(dh - net)))
    if not parts:
        empty = np.zeros(0)
        return WindowSeries(empty, empty, empty, empty, empty, empty, contact_s)
    s, e, z, er, zr, bal = (np.concatenate(x) for x in zip(*parts, strict=True))
    return WindowSeries(s, e, z, er, zr, bal, contact_s)


def port_energy(columns: Mapping[str, Sequence[float] | np.ndarray], window: float = 2.0,
                max_gap: float = 0.1) -> PortEnergy:
    """Integrated port powers over every ``window`` s stretch fully in contact, max over the windows.

    Parameters
    ----------
    columns : mapping
        Arrays of equal length: ``t`` [s] (strictly increasing), ``power_ext``, ``power_z``, ``dissipation`` [W],
        ``hamiltonian`` [J], ``in_contact`` (0/1). Rows with a non-finite value are left out (and so break a run
        only where they leave a gap above ``max_gap``).
    window : float
        Window length [s], > 0.
    max_gap : float
        Longest step [s] between two samples inside one contact run, > 0.

    Returns
    -------
    PortEnergy

    Raises
    ------
    EnergyError
        A column is missing or of the wrong length, ``t`` is not increasing, or window / max_gap is not > 0.
    """
    w = window_series(columns, window, max_gap)
    bal = float(np.max(w.balance)) if w.balance.size else math.nan
    return PortEnergy(window, int(w.t_start.size), w.contact_s, _figure(w.t_start, w.ext, w.ext_rect),
                      _figure(w.t_start, w.z, w.z_rect), bal)


def read_columns(path: str | Path, names: Sequence[str] = COLUMNS) -> dict[str, np.ndarray]:
    """The columns ``names`` (default :data:`COLUMNS`) of a flight CSV (offboard fly ``--log-dir``) as float
    arrays (empty cells NaN).

    Raises
    ------
    EnergyError
        The file is missing, empty, or lacks one of the columns.
    """
    p = Path(path)
    if not p.is_file():
        raise EnergyError(f"{p}: no such file")
    with p.open(newline="") as fh:
        reader = csv.DictReader(fh)
        header = reader.fieldnames or []
        missing = [c for c in names if c not in header]
        if missing:
            raise EnergyError(f"{p}: not a flight CSV of offboard fly: missing column(s) {', '.join(missing)}")
        out: dict[str, list[float]] = {c: [] for c in names}
        for row in reader:
            for c in names:
                cell = (row.get(c) or "").strip()
                try:
                    out[c].append(float(cell) if cell else math.nan)
                except ValueError:
                    raise EnergyError(f"{p}, line {reader.line_num}: column {c!r} is not a number: {cell!r}") from None
    return {c: np.asarray(v, dtype=float) for c, v in out.items()}


def port_energy_csv(path: str | Path, window: float = 2.0, max_gap: float = 0.1) -> PortEnergy:
    """:func:`port_energy` of a flight CSV (see :func:`read_columns`)."""
    return port_energy(read_columns(path), window, max_gap)


def check_tolerance(result: PortEnergy, tolerance_j: float) -> str | None:
    """None when ∫P_ext over every window stays ≤ ``tolerance_j`` [J] (and a window exists); else why not."""
    if not (math.isfinite(tolerance_j) and tolerance_j >= 0.0):
        raise EnergyError(f"tolerance must be a finite number of joules >= 0, got {tolerance_j!r}")
    if result.windows == 0:
        return f"no {result.window:g} s window fully in contact (contact {result.contact_s:.2f} s in all)"
    if result.ext.max_j > tolerance_j:
        return (f"energy generated at the interaction port: ∫P_ext = {result.ext.max_j:.4f} J over the "
                f"{result.window:g} s from t = {result.ext.t_start:.3f} s, above the tolerance {tolerance_j:g} J")
    return None


#: The estimate, the FT sensor reading at the CoG and the generalised velocities, for :func:`estimate_error_energy`.
ESTIMATE_COLUMNS: tuple[str, ...] = (
    "obs_fx", "obs_fy", "obs_fz", "obs_tx", "obs_ty", "obs_tz", "ft_fx", "ft_fy", "ft_fz", "ft_tx", "ft_ty", "ft_tz",
    "vx", "vy", "vz", "p", "q", "r",
)


@dataclass(frozen=True)
class EstimateEnergy:
    """What the wrench estimate's error does to ∫P_ext over the windows fully in contact (observer flights).

    Attributes
    ----------
    windows : int
        Windows with the estimate and the sensor reading at every step.
    bound_j : float
        max over windows of Σ_i (∫e_i² dt)^½ (∫q̇_i² dt)^½ [J], e = ŵ − w_FT (force world, torque body), q̇ = (ẋ, ω):
        the Cauchy–Schwarz bound of |∫(ŵ − w)·q̇ dt| over the window (for m_d = m, where P_ext = f·ẋ + τ·ω).
    actual_j : float
        max over windows of ∫(ŵ − w_FT)·q̇ dt [J]: the part of ∫P_ext the estimate added.
    """

    windows: int
    bound_j: float
    actual_j: float


def estimate_error_energy(columns: Mapping[str, Sequence[float] | np.ndarray], window: float = 2.0,
                          max_gap: float = 0.1) -> EstimateEnergy:
    """Bound and value of the estimate error's share of ∫P_ext over every ``window`` s fully in contact.

    Parameters
    ----------
    columns : mapping
        ``t``, ``in_contact`` and :data:`ESTIMATE_COLUMNS` (N, N m, m/s, rad/s); steps lacking the estimate or
        the sensor reading (NaN) are left out, and so end a run where they leave a gap above ``max_gap``.
    window, max_gap : float
        As :func:`port_energy`.

    Raises
    ------
    EnergyError
        A column is missing or of the wrong length, ``t`` is not increasing, or window / max_gap is not > 0.
    """
    cols = _validated(columns, window, max_gap, ("t", "in_contact", *ESTIMATE_COLUMNS),
                      "an offboard fly --wrench observer CSV's")
    t = cols["t"]
    err = [cols[f"obs_{a}"] - cols[f"ft_{a}"] for a in ("fx", "fy", "fz", "tx", "ty", "tz")]
    vel = [cols[c] for c in ("vx", "vy", "vz", "p", "q", "r")]
    bounds: list[np.ndarray] = []
    actual: list[np.ndarray] = []
    for a, b in _runs(t, cols["in_contact"] > 0.5, max_gap):
        tr = t[a:b]
        total = np.zeros(0)
        for e, v in zip(err, vel, strict=True):
            _, ee, _ = _window_integrals(tr, e[a:b] ** 2, window)
            _, vv, _ = _window_integrals(tr, v[a:b] ** 2, window)
            term = np.sqrt(np.maximum(ee, 0.0) * np.maximum(vv, 0.0))
            total = term if total.size == 0 else total + term
        _, act, _ = _window_integrals(tr, sum(e[a:b] * v[a:b] for e, v in zip(err, vel, strict=True)), window)
        if total.size:
            bounds.append(total)
            actual.append(act)
    if not bounds:
        return EstimateEnergy(0, math.nan, math.nan)
    bd, ac = np.concatenate(bounds), np.concatenate(actual)
    return EstimateEnergy(int(bd.size), float(np.max(bd)), float(np.max(ac)))
