"""The desired physics as a MAVLink parameter table, for in-flight reconfiguration from a ground station.

The app answers the parameter protocol for its own component (PARAM_REQUEST_LIST, PARAM_REQUEST_READ, PARAM_SET
→ PARAM_VALUE). This module is the protocol-free part: names, indices, current values, and the validation of a
PARAM_SET by the same rules as the configuration (:class:`~offboard.physics.params.DesiredPhysics` and eq. 36 via
:func:`~offboard.physics.params.check_compatible`). A refused value leaves the table unchanged and gives the
reason, which the app sends as a STATUSTEXT while echoing the unchanged value.

Parameters (all REAL32 on the wire; ids at most 16 characters):

=============  ======================================  ==========
name           meaning                                 unit
=============  ======================================  ==========
IDA_MASS       desired mass m_d                        kg
IDA_N_XX/YY/ZZ diagonal of the desired inertia N       kg m²
IDA_KP_R/P/Y   diagonal of the stiffness K_P           N m/rad
IDA_KT         thrust damping k̄_T                      N s/m
IDA_KR_R/P/Y   diagonal of the rotational damping K̄_R  N m s/rad
IDA_ATT_R/P/Y  desired attitude η* (roll, pitch, yaw)  rad
=============  ======================================  ==========

Off-diagonal terms of N, K_P and K̄_R, when the configuration has them, are kept as they are.

:class:`FlightParams` is the same table as a running flight sees it. Every task's outer loop chooses η* at
every control cycle (the position loop tilts the thrust axis to hold the position; the step task adds its
offsets), so a fixed η* from the table would be overwritten one cycle later. Hence, in flight:

* ``IDA_ATT_R`` / ``IDA_ATT_P`` are read-only: they read the roll / pitch of the η* in force at the last control
  cycle; a PARAM_SET is refused with that reason (move the position target instead).
* ``IDA_ATT_Y`` is the task's heading target ψ* [rad, world NED, wrapped to (−π, π]]: reading gives the heading
  the task holds (the step task's yaw offsets are added on top of it), setting it turns the vehicle to the new
  heading through the desired body's own yaw dynamics. The app decides which tasks may be turned (not the slide,
  whose tool is in contact along +x).
* Every other parameter changes the desired body; the app applies an accepted body before its next control step.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

from offboard.physics.params import DesiredPhysics, ParameterError, VehicleParams, check_compatible
from offboard.physics.rotations import Mat3, Vec3, wrap_angle

__all__ = ["ATTITUDE_PARAMS", "PARAM_NAMES", "DesiredParamTable", "FlightParams", "SetResult"]

_MATRIX_PARAMS = {
    "IDA_N_XX": ("inertia", 0), "IDA_N_YY": ("inertia", 1), "IDA_N_ZZ": ("inertia", 2),
    "IDA_KP_R": ("stiffness", 0), "IDA_KP_P": ("stiffness", 1), "IDA_KP_Y": ("stiffness", 2),
    "IDA_KR_R": ("damping_rot", 0), "IDA_KR_P": ("damping_rot", 1), "IDA_KR_Y": ("damping_rot", 2),
}
_ATTITUDE_PARAMS = {"IDA_ATT_R": 0, "IDA_ATT_P": 1, "IDA_ATT_Y": 2}
PARAM_NAMES: tuple[str, ...] = ("IDA_MASS", *_MATRIX_PARAMS, "IDA_KT", *_ATTITUDE_PARAMS)
ATTITUDE_PARAMS: tuple[str, ...] = tuple(_ATTITUDE_PARAMS)


@dataclass(frozen=True)
class SetResult:
    """Outcome of :meth:`DesiredParamTable.set`.

    Attributes
    ----------
    accepted : bool
        Whether the new value is in force.
    name : str
        The parameter id.
    value : float
        The value now in force (the old one when refused) — what PARAM_VALUE must echo.
    desired : DesiredPhysics
        The desired body now in force.
    reason : str
        Empty when accepted; otherwise why, for a STATUSTEXT.
    """

    accepted: bool
    name: str
    value: float
    desired: DesiredPhysics
    reason: str = ""


def _with_diag(m: Mat3, i: int, v: float) -> Mat3:
    rows = [list(r) for r in m]
    rows[i][i] = v
    return tuple(tuple(r) for r in rows)  # type: ignore[return-value]


class DesiredParamTable:
    """The desired body seen as named parameters.

    Parameters
    ----------
    vehicle : VehicleParams
        The real vehicle (for the eq. 36 check).
    desired : DesiredPhysics
        The desired body at start.
    """

    def __init__(self, vehicle: VehicleParams, desired: DesiredPhysics) -> None:
        check_compatible(vehicle, desired)
        self.vehicle = vehicle
        self.desired = desired

    @property
    def count(self) -> int:
        """Number of parameters (param_count)."""
        return len(PARAM_NAMES)

    @staticmethod
    def index(name: str) -> int:
        """param_index of ``name``; raises KeyError for an unknown name."""
        return PARAM_NAMES.index(name)

    def value(self, name: str) -> float:
        """Current value of ``name``; raises KeyError for an unknown name."""
        d = self.desired
        if name == "IDA_MASS":
            return d.mass
        if name == "IDA_KT":
            return d.damping_thrust
        if name in _MATRIX_PARAMS:
            attr, i = _MATRIX_PARAMS[name]
            return getattr(d, attr)[i][i]
        if name in _ATTITUDE_PARAMS:
            return d.attitude[_ATTITUDE_PARAMS[name]]
        raise KeyError(name)

    def items(self) -> list[tuple[str, float]]:
        """(name, value) in index order."""
        return [(n, self.value(n)) for n in PARAM_NAMES]

    def set(self, name: str, value: float) -> SetResult:
        """Validate and apply one PARAM_SET; never raises for a bad value (it is refused with a reason)."""
        if name not in PARAM_NAMES:
            return SetResult(False, name, math.nan, self.desired, f"unknown parameter {name!r}")
        old = self.value(name)
        try:
            v = float(value)
        except (TypeError, ValueError):
            return SetResult(False, name, old, self.desired, f"{name}: not a number")
        if not math.isfinite(v):
            return SetResult(False, name, old, self.desired, f"{name}: value must be finite")
        d = self.desired
        try:
            if name == "IDA_MASS":
                new = replace(d, mass=v)
            elif name == "IDA_KT":
                new = replace(d, damping_thrust=v)
            elif name in _MATRIX_PARAMS:
                attr, i = _MATRIX_PARAMS[name]
                new = replace(d, **{attr: _with_diag(getattr(d, attr), i, v)})
            else:
                att = list(d.attitude)
                att[_ATTITUDE_PARAMS[name]] = v
                new = replace(d, attitude=tuple(att))
            check_compatible(self.vehicle, new)
        except ParameterError as exc:
            return SetResult(False, name, old, self.desired, f"{name} refused: {exc}")
        self.desired = new
        return SetResult(True, name, self.value(name), new)


class FlightParams:
    """The parameter table of a running flight: the desired body plus the in-flight meaning of ``IDA_ATT_*``.

    Parameters
    ----------
    table : DesiredParamTable
        The desired body (validation of every physical parameter).
    apply : callable
        Called with the new :class:`DesiredPhysics` of an accepted physical set, before :meth:`set` returns; it
        may raise :class:`ParameterError`, and then the set is refused with that reason and the table keeps the
        old body.
    live_attitude : callable
        η* [rad] (ZYX) in force at the last control cycle, or None before the first one.
    heading : callable
        The heading target ψ* [rad] the task holds, or None (no task yet, or one without a heading).
    set_heading : callable
        Turn the task to a new heading [rad, wrapped]; returns "" when done, otherwise why it was refused.
    """

    def __init__(
        self, table: DesiredParamTable, apply: Callable[[DesiredPhysics], None],
        live_attitude: Callable[[], Vec3 | None] = lambda: None,
        heading: Callable[[], float | None] = lambda: None,
        set_heading: Callable[[float], str] = lambda _yaw: "IDA_ATT_Y: no task holds a heading",
    ) -> None:
        self.table = table
        self._apply = apply
        self._live = live_attitude
        self._heading = heading
        self._set_heading = set_heading

    names = PARAM_NAMES

    @property
    def count(self) -> int:
        """Number of parameters (param_count)."""
        return len(PARAM_NAMES)

    @property
    def desired(self) -> DesiredPhysics:
        """The desired body in force (its η* is the configuration's; the tasks set the live one)."""
        return self.table.desired

    @staticmethod
    def index(name: str) -> int:
        """param_index of ``name``; raises KeyError for an unknown name."""
        try:
            return PARAM_NAMES.index(name)
        except ValueError:
            raise KeyError(name) from None

    def value(self, name: str) -> float:
        """Value now in force [SI]; raises KeyError for an unknown name (see the module docstring for IDA_ATT_*)."""
        if name in _ATTITUDE_PARAMS:
            i = _ATTITUDE_PARAMS[name]
            if i == 2:
                h = self._heading()
                if h is not None:
                    return float(h)
            live = self._live()
            if live is not None:
                return float(live[i])
        return self.table.value(name)

    def set(self, name: str, value: float) -> SetResult:
        """Validate and apply one PARAM_SET; never raises for a bad value (it is refused with a reason)."""
        d = self.table.desired
        if name not in PARAM_NAMES:
            return SetResult(False, name, math.nan, d, f"unknown parameter {name!r}")
        old = self.value(name)
        if name in ("IDA_ATT_R", "IDA_ATT_P"):
            return SetResult(False, name, old, d, f"{name} is read-only in flight: the position loop sets roll/pitch "
                                                  "of eta* every cycle (move the target instead)")
        try:
            v = float(value)
        except (TypeError, ValueError):
            return SetResult(False, name, old, d, f"{name}: not a number")
        if not math.isfinite(v):
            return SetResult(False, name, old, d, f"{name}: value must be finite")
        if name == "IDA_ATT_Y":
            yaw = wrap_angle(v)
            why = self._set_heading(yaw)
            if why:
                return SetResult(False, name, old, d, why)
            return SetResult(True, name, self.value(name), d)
        res = self.table.set(name, v)
        if not res.accepted:
            return res
        try:
            self._apply(res.desired)
        except ParameterError as exc:
            self.table.desired = d
            return SetResult(False, name, old, d, f"{name} refused: {exc}")
        return res
