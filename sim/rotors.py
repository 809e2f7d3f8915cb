"""Quad-X rotors: motor lag, thrust curve and the physical wrench they apply to the body.

Per rotor i (body FRD, hub position r_i relative to the CoG):

* command x_i is saturated to [0, 1] (a non-finite command raises :class:`ValueError`);
* the commanded thrust is ``T_max (f x² + (1 − f) x)`` with f the thrust model factor (PX4 ``THR_MDL_FAC``);
* the actual thrust follows it through a first-order lag of time constant τ_m, discretised exactly for a
  command held over the step: ``T ← T_cmd + (T − T_cmd) exp(−dt/τ_m)`` (τ_m = 0: instantaneous);
* the rotor force is ``F_i = (0, 0, −T_i)`` (body FRD, along −z_b) at r_i, so the body torque is
  ``Σ r_i × F_i + Σ s_i k_Q T_i e₃`` where s_i = +1 for a CCW rotor seen from above (its reaction torque on the
  body is +z FRD) and k_Q [m] the torque coefficient.

The wrench is computed from the rotor positions, not from a mixer matrix: an asymmetric rotor layout or a
displaced CoG produces the torques it physically would.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from offboard.config.airframe import Airframe
from offboard.physics.params import ParameterError
from offboard.physics.rotations import Vec3

__all__ = ["QuadRotors", "RotorParams"]

_UNSET = object()  # no step size validated yet


@dataclass(frozen=True)
class RotorParams:
    """Geometry and characteristics of the four rotors.

    Parameters
    ----------
    positions : 4 × 3 floats
        Hub positions r_i [m] in body FRD relative to the CoG (PX4 quad-X order FR, RL, FL, RR).
    spin : 4 ints
        +1 CCW seen from above (reaction torque +z FRD), −1 CW; two of each (as :mod:`offboard.config.airframe`).
    max_thrust : float
        Thrust [N] of one rotor at full command, > 0.
    torque_coefficient : float
        k_Q [m]: rotor drag torque [N m] per newton of thrust, ≥ 0.
    time_constant : float
        Motor lag τ_m [s], ≥ 0 (0 = instantaneous).
    thrust_model_factor : float
        f in [0, 1]: thrust fraction = f x² + (1 − f) x for command x.
    """

    positions: tuple[Vec3, Vec3, Vec3, Vec3]
    spin: tuple[int, int, int, int]
    max_thrust: float
    torque_coefficient: float
    time_constant: float = 0.0
    thrust_model_factor: float = 0.0

    def __post_init__(self) -> None:
        pos = np.asarray(self.positions, dtype=float)
        if pos.shape != (4, 3) or not np.all(np.isfinite(pos)):
            raise ParameterError(f"rotor positions must be 4 finite rows of 3 numbers [m], got {self.positions!r}")
        object.__setattr__(self, "positions", tuple(tuple(float(x) for x in row) for row in pos))
        try:
            spin = tuple(int(s) for s in self.spin)
        except (TypeError, ValueError):
            raise ParameterError(f"rotor spin must be four entries of +1 (CCW) or -1 (CW), got {self.spin!r}") from None
        if len(spin) != 4 or any(s not in (1, -1) for s in spin) or sum(spin) != 0:
            # Two of each, as offboard.config.airframe requires: otherwise the rotors cannot make a zero yaw torque.
            raise ParameterError(
                f"rotor spin must be four entries of +1 (CCW) or -1 (CW), two of each; got {self.spin!r}"
            )
        object.__setattr__(self, "spin", spin)
        for name, lo in (("max_thrust", None), ("torque_coefficient", 0.0), ("time_constant", 0.0)):
            v = float(getattr(self, name))
            if not math.isfinite(v) or (v <= 0.0 if lo is None else v < lo):
                rule = "> 0" if lo is None else ">= 0"
                raise ParameterError(f"rotor {name} must be finite and {rule}, got {getattr(self, name)!r}")
            object.__setattr__(self, name, v)
        f = float(self.thrust_model_factor)
        if not 0.0 <= f <= 1.0:
            raise ParameterError(f"rotor thrust_model_factor must be in [0, 1], got {self.thrust_model_factor!r}")
        object.__setattr__(self, "thrust_model_factor", f)

    @classmethod
    def from_airframe(cls, airframe: Airframe) -> RotorParams:
        """The rotors of a vehicle file."""
        return cls(
            airframe.rotor_positions,
            airframe.rotor_spin,
            airframe.max_thrust,
            airframe.torque_coefficient,
            airframe.motor_time_constant,
            airframe.thrust_model_factor,
        )

    def thrust_fraction(self, command: float) -> float:
        """Thrust fraction f x² + (1 − f) x of full thrust for a command x (saturated to [0, 1])."""
        x = 0.0 if command < 0.0 else (1.0 if command > 1.0 else float(command))
        f = self.thrust_model_factor
        return f * x * x + (1.0 - f) * x

    def command_for_thrust(self, thrust: float) -> float:
        """Command x in [0, 1] whose steady thrust is ``thrust`` [N] (inverse of the thrust curve).

        Raises
        ------
        ValueError
            If ``thrust`` is outside [0, max_thrust].
        """
        y = float(thrust) / self.max_thrust
        if not (0.0 <= y <= 1.0 + 1e-12):
            raise ValueError(f"rotor thrust {thrust!r} N is outside [0, {self.max_thrust:g}] N")
        y = min(y, 1.0)
        f = self.thrust_model_factor
        if f < 1e-12 or y <= 0.0:
            return y
        # f x² + (1 − f) x − y = 0, positive root, written to avoid cancellation.
        b = 1.0 - f
        return 2.0 * y / (b + math.sqrt(b * b + 4.0 * f * y))

    def allocation_matrix(self) -> np.ndarray:
        """4×4 matrix A with (ρ, τ̄_x, τ̄_y, τ̄_z) = A T for rotor thrusts T [N] (physics, for inverse use).

        Rows: total thrust along −z_b [N], then the body torque [N m] (FRD) of ``Σ r_i × F_i + s_i k_Q T_i e₃``.
        """
        A = np.zeros((4, 4))
        for i, ((rx, ry, _rz), s) in enumerate(zip(self.positions, self.spin, strict=True)):
            A[:, i] = (1.0, -ry, rx, s * self.torque_coefficient)
        return A

    def thrusts_for_wrench(self, thrust: float, torque_body: Sequence[float]) -> tuple[float, float, float, float]:
        """Rotor thrusts [N] producing total thrust ρ [N] and body torque τ̄ [N m] (no saturation applied)."""
        sol = np.linalg.solve(self.allocation_matrix(), np.array([thrust, *torque_body], dtype=float))
        return tuple(float(x) for x in sol)  # type: ignore[return-value]


class QuadRotors:
    """Four rotors with first-order lag and saturation.

    Parameters
    ----------
    params : RotorParams
        Geometry and characteristics.
    commands : 4 floats, optional
        Initial commands in [0, 1]; the rotor thrusts start at their steady values (default 0: stopped).
    """

    def __init__(self, params: RotorParams, commands: Sequence[float] | None = None) -> None:
        self.params = params
        self._pos = params.positions
        self._kq = tuple(s * params.torque_coefficient for s in params.spin)
        # the wrench's coefficients per rotor, flat: (r_y, r_x, s k_Q) of rotors 0..3 (see wrench())
        self._wc = tuple(v for (rx, ry, _rz), kq in zip(self._pos, self._kq, strict=True) for v in (ry, rx, kq))
        self._lag_h: object = _UNSET  # the last step dt [s] and its lag factor exp(-dt/tau_m) (None: no lag)
        self._lag_a: float | None = None
        self._last_in: Sequence[float] | None = None  # the last commands stepped with, and their steady thrusts [N]
        self._targets = (0.0, 0.0, 0.0, 0.0)
        cmds = (0.0, 0.0, 0.0, 0.0) if commands is None else self._saturate(commands)
        self._commands = cmds
        self._thrusts = tuple(params.max_thrust * params.thrust_fraction(x) for x in cmds)

    @classmethod
    def from_airframe(cls, airframe: Airframe, commands: Sequence[float] | None = None) -> QuadRotors:
        """Rotors of a vehicle file."""
        return cls(RotorParams.from_airframe(airframe), commands)

    @staticmethod
    def _saturate(commands: Sequence[float]) -> tuple[float, float, float, float]:
        if len(commands) != 4:
            raise ValueError(f"expected 4 motor commands, got {len(commands)}")
        out = []
        for c in commands:
            x = float(c)
            if not math.isfinite(x):
                raise ValueError(f"motor command must be finite, got {tuple(commands)!r}")
            out.append(0.0 if x < 0.0 else (1.0 if x > 1.0 else x))
        return tuple(out)  # type: ignore[return-value]

    # ------------------------------------------------------------------ state
    @property
    def commands(self) -> tuple[float, float, float, float]:
        """Last commands after saturation to [0, 1]."""
        return self._commands

    @property
    def thrusts(self) -> tuple[float, float, float, float]:
        """Actual per-rotor thrusts [N] (after the motor lag)."""
        return self._thrusts  # type: ignore[return-value]

    def hover_commands(self, mass: float, gravity: float = 9.81) -> tuple[float, float, float, float]:
        """Exact per-motor commands whose steady thrusts give ρ = m g and zero body torque.

        Solves the physical allocation (rotor positions and spins) and inverts the thrust curve.

        Raises
        ------
        ValueError
            If the layout cannot hover that mass (a rotor would need a thrust outside [0, max_thrust]).
        """
        t = self.params.thrusts_for_wrench(float(mass) * float(gravity), (0.0, 0.0, 0.0))
        try:
            return tuple(self.params.command_for_thrust(x) for x in t)  # type: ignore[return-value]
        except ValueError as exc:
            raise ValueError(f"cannot hover {mass} kg with these rotors: {exc}") from None

    # ------------------------------------------------------------------ dynamics
    def step(self, dt: float, commands: Sequence[float]) -> None:
        """Advance the motor lag by ``dt`` [s] with ``commands`` (saturated to [0, 1]) held over the step.

        Raises
        ------
        ValueError
            If ``dt`` is not finite and > 0, or a command is not finite.
        """
        if dt != self._lag_h:  # a new step size (the emulator's is fixed): validated once, its lag factor cached
            self._set_step(dt)
        last = self._last_in
        # the commands of the last step again (the autopilot's loops run every n_ctrl steps): a list or tuple equal
        # by value gives the same steady thrusts
        if last is not None and type(commands) is type(last) and commands == last:
            T0, T1, T2, T3 = self._targets
        else:
            T0, T1, T2, T3 = self._set_commands(commands)
        a = self._lag_a
        if a is None:
            self._thrusts = (T0, T1, T2, T3)
            return
        t0, t1, t2, t3 = self._thrusts
        self._thrusts = (T0 + (t0 - T0) * a, T1 + (t1 - T1) * a, T2 + (t2 - T2) * a, T3 + (t3 - T3) * a)

    def _set_commands(self, commands: Sequence[float]) -> tuple[float, float, float, float]:
        """Saturate ``commands`` and keep them, with their steady thrusts [N] (returned), for the next steps."""
        try:
            c0, c1, c2, c3 = commands
            x0, x1, x2, x3 = float(c0), float(c1), float(c2), float(c3)
        except (TypeError, ValueError):
            self._saturate(commands)  # raises the message of a wrong count or a non-number
            raise
        if not (math.isfinite(x0) and math.isfinite(x1) and math.isfinite(x2) and math.isfinite(x3)):
            raise ValueError(f"motor command must be finite, got {tuple(commands)!r}")
        # saturated to [0, 1]; the same arithmetic as the loop it replaces, written out for the 4 rotors
        x0 = 0.0 if x0 < 0.0 else (1.0 if x0 > 1.0 else x0)
        x1 = 0.0 if x1 < 0.0 else (1.0 if x1 > 1.0 else x1)
        x2 = 0.0 if x2 < 0.0 else (1.0 if x2 > 1.0 else x2)
        x3 = 0.0 if x3 < 0.0 else (1.0 if x3 > 1.0 else x3)
        self._commands = (x0, x1, x2, x3)
        p = self.params
        f = p.thrust_model_factor
        tmax = p.max_thrust
        g = 1.0 - f
        T0 = tmax * (f * x0 * x0 + g * x0)
        T1 = tmax * (f * x1 * x1 + g * x1)
        T2 = tmax * (f * x2 * x2 + g * x2)
        T3 = tmax * (f * x3 * x3 + g * x3)
        # compared with ==, by value (a copy: a caller may change its list in place); NaN never equals, so a
        # non-finite command is always refused above. -0.0 == 0.0: both give the same thrust.
        self._last_in = commands if type(commands) is tuple else (list(commands) if type(commands) is list else None)
        self._targets = (T0, T1, T2, T3)
        return self._targets

    def _set_step(self, dt: float) -> None:
        try:
            h = float(dt)
        except (TypeError, ValueError):
            raise ValueError(f"rotor step dt must be a number [s], got {dt!r}") from None
        if not (math.isfinite(h) and h > 0.0):
            raise ValueError(f"rotor step dt must be finite and > 0 [s], got {dt!r}")
        tc = self.params.time_constant
        self._lag_a = math.exp(-h / tc) if tc > 0.0 else None
        self._lag_h = dt

    def wrench(self) -> tuple[float, Vec3]:
        """Total thrust ρ [N] along −z_b and body torque τ̄ [N m] (FRD, about the CoG) of the actual thrusts."""
        # r × (0, 0, −T) = (−r_y T, r_x T, 0) (the hub height r_z does not matter for a force along z_b); reaction
        # torque s k_Q T about +z_b. Summed rotor by rotor from zero, as a loop over the rotors would.
        T0, T1, T2, T3 = self._thrusts
        y0, x0, k0, y1, x1, k1, y2, x2, k2, y3, x3, k3 = self._wc
        return (0.0 + T0 + T1 + T2 + T3,
                (0.0 - y0 * T0 - y1 * T1 - y2 * T2 - y3 * T3, 0.0 + x0 * T0 + x1 * T1 + x2 * T2 + x3 * T3,
                 0.0 + k0 * T0 + k1 * T1 + k2 * T2 + k3 * T3))
