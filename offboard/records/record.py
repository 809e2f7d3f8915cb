"""The record of one control cycle (:class:`CycleRecord`): what the sinks consume, and the CSV's schema.

The CSV of a flight has one row per cycle, its columns are :data:`CSV_COLUMNS` (schema version
:data:`CSV_SCHEMA_VERSION`, written into the run's summary), derived from the record's fields in order: each
field is one column or a group of columns (``position`` → ``x, y, z``). Frames and units: position world NED [m],
velocity [m/s], Euler angles ZYX [rad], body rates FRD [rad/s], η* [rad], z = (z_ρ [N], z_τ [rad/s²]), f_e world
NED [N], τ_e body FRD [N m], ρ [N], τ̄ body FRD [N m], energies [J], powers [W], latency [ms]. Cells that do not
exist (no observer, no sensor reading) are empty.
"""

from __future__ import annotations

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


def _columns() -> tuple[str, ...]:
    cols: list[str] = []
    for f in fields(CycleRecord):
        if f.name in _NOT_IN_CSV:
            continue
        cols.extend(_GROUPS.get(f.name, (f.name,)))
    return tuple(cols)


CSV_COLUMNS: tuple[str, ...] = _columns()
