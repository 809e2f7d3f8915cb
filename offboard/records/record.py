"""The record of one control cycle (:class:`CycleRecord`): what the sinks consume, and the CSV's schema.

The CSV of a flight has one row per cycle, its columns are :data:`CSV_COLUMNS` (schema version
:data:`CSV_SCHEMA_VERSION`, written into the run's summary), derived from the record's fields in order: each
field is one column or a group of columns (``position`` → ``x, y, z``). Frames and units: position world NED [m],
velocity [m/s], Euler angles ZYX [rad], body rates FRD [rad/s], η* [rad], z = (z_ρ [N], z_τ [rad/s²]), f_e world
NED [N], τ_e body FRD [N m], ρ [N], τ̄ body FRD [N m], energies [J], powers [W], latency [ms]. Cells that do not
exist (no observer, no sensor reading) are empty.
"""

from __future__ import annotations

import csv
import io
import re
from dataclasses import dataclass, fields
from typing import Any

from offboard.physics.rotations import Vec3
from offboard.telemetry.state import Source

__all__ = ["CSV_COLUMNS", "CSV_SCHEMA_VERSION", "CycleRecord"]

CSV_SCHEMA_VERSION = 1

_GROUPS: dict[str, tuple[str, ...]] = {
    "position": ("x", "y", "z"),
    "velocity": ("vx", "vy", "vz"),
    "euler": ("roll", "pitch", "yaw"),
    "rates": ("p", "q", "r"),
    "target": ("target_x", "target_y", "target_z"),
    "attitude_sp": ("att_roll", "att_pitch", "att_yaw"),
    "z": ("z_rho", "z_tau_r", "z_tau_p", "z_tau_y"),
    "force_ext": ("f_ex", "f_ey", "f_ez"),
    "torque_ext": ("t_ex", "t_ey", "t_ez"),
    "thrust": ("rho",),
    "torque_bar": ("tau_bar_x", "tau_bar_y", "tau_bar_z"),
    "setpoint": ("sp_0", "sp_1", "sp_2", "sp_3"),
    # --wrench observer: f̂_e world [N], τ̂_e body [N m] (raw, bias removed), validity, fed to (38)/(8)
    "observer": ("obs_fx", "obs_fy", "obs_fz", "obs_tx", "obs_ty", "obs_tz", "obs_valid", "obs_used"),
    # the tool's FT reading moved to the CoG (same frames), when there is one
    "sensor": ("ft_fx", "ft_fy", "ft_fz", "ft_tx", "ft_ty", "ft_tz"),
}
_NOT_IN_CSV = frozenset({"hover_reached", "done", "reason", "contact_force", "sources"})


@dataclass(slots=True)
class CycleRecord:
    """One control cycle: its inputs, the task's and the law's outputs, the setpoint, and where inputs came from.

    The fields up to ``param_set`` are the CSV's columns, in order (see the module docstring); ``latency_ms`` and
    ``param_set`` are filled by the supervisor once the setpoint has left. The rest are for the sinks: the task's
    ``hover_reached`` / ``done`` / ``reason``, the contact normal force [N] used for contact detection, and
    ``sources``: (system, component, message) of the attitude, position and wrench samples used (None: unknown).
    """

    t: float
    phase: str
    position: Vec3
    velocity: Vec3
    euler: Vec3
    rates: Vec3
    target: Vec3
    attitude_sp: Vec3
    z: tuple[float, float, float, float]
    force_ext: Vec3
    torque_ext: Vec3
    thrust: float
    torque_bar: Vec3
    setpoint: tuple[float, float, float, float]
    saturated: bool
    hamiltonian: float
    kinetic: float
    potential: float
    power_z: float
    power_ext: float
    dissipation: float
    latency_ms: float
    in_contact: bool
    observer: tuple[float, float, float, float, float, float, bool, bool] | None
    sensor: tuple[Vec3, Vec3] | None
    param_set: str = ""
    hover_reached: bool = False
    done: bool = False
    reason: str = ""
    contact_force: float | None = None
    sources: tuple[Source | None, Source | None, Source | None] = (None, None, None)

    def row(self) -> list[Any]:
        """The CSV row (:data:`CSV_COLUMNS`): floats, ints for flags, "" for cells that do not exist."""
        obs = self.observer
        ft = self.sensor
        return [
            self.t, self.phase, *self.position, *self.velocity, *self.euler, *self.rates, *self.target,
            *self.attitude_sp, *self.z, *self.force_ext, *self.torque_ext, self.thrust, *self.torque_bar,
            *self.setpoint, int(self.saturated), self.hamiltonian, self.kinetic, self.potential, self.power_z,
            self.power_ext, self.dissipation, self.latency_ms, int(self.in_contact),
            *((*obs[:6], int(obs[6]), int(obs[7])) if obs is not None else ("",) * 8),
            *((*ft[0], *ft[1]) if ft is not None else ("",) * 6),
            self.param_set,
        ]

    def csv_line(self) -> str:
        """The CSV line of :meth:`row` as the flight's log writes it (``"%.6g"`` floats, ints for flags, empty cells
        for what does not exist, ``\\r\\n``), formatted in one ``%`` of the record's fields: no row list, no
        per-cell type test. A text cell that :mod:`csv` would quote (a comma, a quote, a line break in the phase
        or ``param_set``), or a cell that is not a number where one belongs, takes the row's own path, so the line
        is always what ``csv.writer`` writes of :meth:`row` (floats ``"%.6g"``, None empty)."""
        phase, param_set = self.phase, self.param_set
        if (type(phase) is not str or type(param_set) is not str or _NEEDS_QUOTES.search(phase) is not None
                or _NEEDS_QUOTES.search(param_set) is not None):
            return _row_line(self.row())
        try:
            return self._line(phase, param_set)
        except TypeError:  # a cell that is not a number (None where a float belongs): the row's own path
            return _row_line(self.row())

    def _line(self, phase: str, param_set: str) -> str:
        """:meth:`csv_line` when every cell is what its column holds (TypeError otherwise)."""
        x, v, e, w, g, a, z, f, tq, tb, sp = (self.position, self.velocity, self.euler, self.rates, self.target,
                                              self.attitude_sp, self.z, self.force_ext, self.torque_ext,
                                              self.torque_bar, self.setpoint)
        head = _HEAD % (
            self.t, phase, x[0], x[1], x[2], v[0], v[1], v[2], e[0], e[1], e[2], w[0], w[1], w[2], g[0], g[1], g[2],
            a[0], a[1], a[2], z[0], z[1], z[2], z[3], f[0], f[1], f[2], tq[0], tq[1], tq[2], self.thrust, tb[0],
            tb[1], tb[2], sp[0], sp[1], sp[2], sp[3], 1 if self.saturated else 0, self.hamiltonian, self.kinetic,
            self.potential, self.power_z, self.power_ext, self.dissipation, self.latency_ms,
            1 if self.in_contact else 0)
        obs, ft = self.observer, self.sensor
        o = (_OBS % (obs[0], obs[1], obs[2], obs[3], obs[4], obs[5], 1 if obs[6] else 0, 1 if obs[7] else 0)
             if obs is not None else _NO_OBS)
        s = _FT % (*ft[0], *ft[1]) if ft is not None else _NO_FT
        return f"{head}{o}{s},{param_set}\r\n"


# csv_line's templates: the cells of row() in order, "%.6g" for the floats, "%d" for the flags
_HEAD = "%.6g,%s," + ",".join(["%.6g"] * 36) + ",%d," + ",".join(["%.6g"] * 7) + ",%d"
_OBS = ",%.6g,%.6g,%.6g,%.6g,%.6g,%.6g,%d,%d"
_NO_OBS = "," * 8
_FT = ",%.6g,%.6g,%.6g,%.6g,%.6g,%.6g"
_NO_FT = "," * 6
_NEEDS_QUOTES = re.compile('[,"\r\n]')


def _row_line(row: list[Any]) -> str:
    """A row (a text cell that needs quoting, a cell of no number) as :func:`csv.writer` writes it, floats
    ``"%.6g"``."""
    buf = io.StringIO()
    csv.writer(buf).writerow(["%.6g" % c if isinstance(c, float) else "" if c is None else str(c)  # noqa: UP031
                              for c in row])
    return buf.getvalue()


def _columns() -> tuple[str, ...]:
    cols: list[str] = []
    for f in fields(CycleRecord):
        if f.name in _NOT_IN_CSV:
            continue
        cols.extend(_GROUPS.get(f.name, (f.name,)))
    return tuple(cols)


CSV_COLUMNS: tuple[str, ...] = _columns()
